"""All numerical tolerances in one place.  Functions expose them as keyword
arguments whose defaults come from here; each comment names the module that
uses the tolerance where it is not obvious.

Parameters of a method that are not tolerances (block sizes, limits on facet
counts beyond those below, mixture weights of the importance sampler, exit
codes, figure sizes) live beside the code that uses them.
"""

#: Generators with a Euclidean norm below this (relative to the largest) are zero.
ZERO_GENERATOR_RTOL = 1e-12
#: Two generators are parallel when |sin(angle)| is below this.
PARALLEL_ATOL = 1e-12
#: A cross-product normal whose norm is below this (relative) is degenerate.
DEGENERATE_NORMAL_RTOL = 1e-10
#: Slack for point-in-zonotope tests, relative to the set's size.
MEMBERSHIP_RTOL = 1e-9
#: Default relative precision of the mRPI outer approximation.
MRPI_RTOL = 1e-6
#: Largest facet count the enumeration of Theorem 5.3 will attempt.
MAX_FACETS = 50_000
#: Default of ``analysis.mrpi_max_terms``: the most powers of ``A - L C`` the mRPI sum may take.
MRPI_MAX_TERMS = 20_000
#: The same limit in three dimensions, where each normal is a 3-vector of 2x2
#: determinants and a million facets take about a second.
MAX_FACETS_3D = 2_000_000
#: Eigenvalues of a covariance below -COV_PSD_ATOL * scale make it indefinite.
COV_PSD_ATOL = 1e-10
#: Symmetry tolerance for covariances (relative).
COV_SYM_RTOL = 1e-9

# --- zonotope geometry -------------------------------------------------------
#: Singular values of a generator matrix below this (relative to the largest)
#: are zero when deciding its rank, i.e. whether a zonotope is flat.
RANK_RTOL = 1e-10
#: Two facet normals closer than this (Euclidean, unit vectors, up to sign)
#: describe the same facet pair and only one of them is kept.
DUPLICATE_NORMAL_ATOL = 1e-9
#: Slack added to the equality rows of the H-representation of a flat
#: zonotope, relative to the set's size, so that points of the set pass.
FLAT_SLACK_RTOL = 1e-12
#: Extra membership slack relative to the magnitude of the centre; covers the
#: round-off of ``A x - b`` for small sets far from the origin.
CENTER_ROUNDOFF_RTOL = 1e-13
#: Primal and dual feasibility tolerance handed to HiGHS for the (scaled)
#: zonotope-norm linear programme.
LP_FEASIBILITY_TOL = 1e-10

# --- fast membership oracle (fdsim.sets.membership) ---------------------------------
#: Widening of each bucket of the planar membership table (in the pseudo-angle
#: key, whose range is [-1, 1]) before it is declared to meet a single edge;
#: covers the rounding of the key and of the bucket index (a few ulp of 4).
ANGULAR_BUCKET_MARGIN = 4e-15
#: Adjacent unit edge normals of a polygon whose sum is shorter than this
#: (a vertex sharper than about this angle) make the planar method decline.
ANGULAR_MIN_TURN = 1e-9
#: Rows (unit directions, scaled hull facets) that agree up to this, relative
#: to the largest entry, are kept once.
MEMBERSHIP_ROW_DEDUP_RTOL = 1e-12
#: An MDF shift ||lambda|| f* below this fraction of the size of R is flagged
#: degenerate: it is at the resolution of floating-point membership tests.
MDF_RESOLUTION_RTOL = 1e-6

# --- numerical coverage (fdsim.analysis.coverage)---------------------------------
#: Largest Gaussian mass of the shell left by dropping the thinnest generators
#: of R before a coverage evaluation (a one-sided error, part of the stated one).
COVERAGE_REDUCE_ATOL = 1e-12
#: A covariance whose smallest eigenvalue is below this (relative) is singular
#: for the coverage computation.
COVERAGE_MIN_EIG_RTOL = 1e-12
#: Largest facet count of R for the spherical-radial coverage (n_y >= 3); a
#: larger R is bracketed by an inner and an outer reduced zonotope.
COVERAGE_MAX_FACETS = 200_000
#: Sobol directions per scrambling (doubled by antithetic pairs), and scramblings.
RQMC_POINTS = 512
RQMC_REPEATS = 8
#: The stated error of a randomised QMC estimate, in standard errors.
RQMC_ERROR_SIGMAS = 4.0
#: Absolute tolerance, on the coverage, of the calibrated confidence scale.
CALIBRATION_ATOL = 1e-9
#: Vertices of R_z within this (whitened) distance of a chord of other vertices
#: are not evaluated in the plane; the coverage is quasi-concave and Lipschitz,
#: so the minimum moves by at most sqrt(pi/2) times this.
COVERAGE_VERTEX_DELTA = 1e-8
#: Tolerance of the inner polygon used to screen vertices (whitened units).
COVERAGE_SCREEN_DELTA = 1e-4
#: ``R`` counts as centred at ``c_z + mu`` (so that the coverage is the same at a
#: vertex of R_z and at its mirror image, and one half of the polygon is searched)
#: when the whitened centres differ by at most this, relative to the set's extent.
COVERAGE_MIRROR_RTOL = 1e-12
#: Frank-Wolfe duality gap, in log-coverage, at which the faulty adversary stops.
ADVERSARY_GAP_TOL = 1e-6
#: Largest facet count of R for which healthy worst-case runs with n_y >= 3 search
#: the vertex of smallest coverage (the spherical-radial rule costs facets x directions).
ADVERSARY_MAX_FACETS = 20_000

# ------------------------------------------------ simulation, statistics and report
#: Computed/reference ratios closer than this (relative) count as one common factor.
RATIO_SPREAD_RTOL = 1e-3      # report/markdown.py
#: Relative tolerance between the MDFs in ``mdf.csv`` and the recomputed ones.
MDF_RTOL = 1e-6      # report/pipeline.py
#: The miss-rate verdict needs the noise-free residual at step K within this
#: relative distance of its steady value lambda f.
TRANSIENT_RTOL = 1e-3      # study.py
#: Eigenvalues of the residual covariance below this, relative to the largest
#: (or absolutely, if all are zero), make it singular.
SINGULAR_RTOL = 1e-12      # methods/compare.py
#: Convergence of the filterpy Riccati iteration: largest change of the gain
#: between two steps, relative to the gain.
KALMAN_ITER_RTOL = 1e-14      # methods/compare.py
#: The stationary bounded error is drawn by a burn-in long enough that the
#: neglected tail is below this fraction of the residual response.
BURN_IN_RTOL = 1e-3      # simulation/engine.py
#: Importance samples of the sampled coverage that drives the faulty adversary for
#: n_y >= 3 (simulation/adversary.py), the seed of its common random numbers, and
#: its Frank-Wolfe iterations (each: a gradient and a 16-point line search).
ADVERSARY_SAMPLES = 20_000
ADVERSARY_SEED = 2024
ADVERSARY_SAMPLED_MAX_ITER = 40
#: Two fault directions whose angle has a sine below this (and a positive cosine)
#: are parallel: no magnitude isolates one from the other (analysis/isolability.py).
PARALLEL_SIN_ATOL = 1e-9
