"""The study layer: one configuration (:mod:`fdsim.model.config`), one run
pipeline (:mod:`fdsim.study.pipeline`) and its result
(:mod:`fdsim.study.result`), with the provenance and the staged writer of the
result files.  It uses the simulation, methods, analysis and model layers."""
