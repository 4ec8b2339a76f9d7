"""PSE Variation engine: parametric space envelope, influence zones, variants.

numpy + scipy only; never imports bpy. Lengths are millimetres throughout.
"""

from .version import __version__

from .envelope.volume import Envelope
from .geometry.mesh import check_mesh, face_areas, vertex_normals, orientation_report
from .geometry.parts import hinge_plate

__all__ = [
    "Envelope",
    "check_mesh",
    "face_areas",
    "vertex_normals",
    "orientation_report",
    "hinge_plate",
]

from .zones.tolerance import Tolerance, Limits, deformation_matrix, deviations, unit_normals
from .zones.radii import solve_radii, eta_table, resolve_frozen, RadiiResult, PSEWarning

__all__ += ["Tolerance", "Limits", "deformation_matrix", "deviations", "unit_normals",
            "solve_radii", "eta_table", "resolve_frozen", "RadiiResult", "PSEWarning"]

from .sampling.sampler import Sampler, correlation_matrix
from .analysis.monte_carlo import monte_carlo, MonteCarloResult, clopper_pearson, calibration_factor, variance_shares
from .study.config import StudyConfig
from .study.pipeline import run_study, load_study, StudyResult, StudyBundle

__all__ += ["Sampler", "correlation_matrix", "monte_carlo", "MonteCarloResult", "clopper_pearson",
            "calibration_factor", "variance_shares", "StudyConfig", "run_study", "load_study",
            "StudyResult", "StudyBundle"]

from .runtime import budget, memory, threads
from .geometry import decks, mesh_files as meshfiles
from .analysis import cluster as distributed
from .study import export, folders as output
from .validation import fitting, sweep
from .sampling import learned as learning, operations
from .reference import measures
from . import reference
from .validation.fitting import fit_measured, FitResult

__all__ += ["budget", "decks", "distributed", "export", "fitting", "learning", "memory", "threads", "measures", "meshfiles", "operations", "output", "reference", "sweep", "fit_measured", "FitResult"]
