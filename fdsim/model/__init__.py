"""The model layer: the scenario file, the validated linear model (1)-(2), the
public :class:`~fdsim.model.system.System`, the model mismatch of ``[truth]``
and the checks at the input boundary.  It uses only the leaves below it
(:mod:`fdsim.sets`, :mod:`fdsim.stats`, :mod:`fdsim.errors`, :mod:`fdsim.choices`)."""
