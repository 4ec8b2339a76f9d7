"""PSE Variation engine: parametric space envelope, influence zones, variants.

numpy + scipy only; never imports bpy. Lengths are millimetres throughout.
"""

__version__ = "0.1.0"

from .envelope import Envelope
from .mesh import check_mesh, face_areas, vertex_normals, orientation_report
from .parts import hinge_plate

__all__ = [
    "Envelope",
    "check_mesh",
    "face_areas",
    "vertex_normals",
    "orientation_report",
    "hinge_plate",
]

from .tolerance import Tolerance, Limits, deformation_matrix, deviations, unit_normals
from .zones import solve_radii, eta_table, resolve_frozen, RadiiResult, PSEWarning

__all__ += ["Tolerance", "Limits", "deformation_matrix", "deviations", "unit_normals",
            "solve_radii", "eta_table", "resolve_frozen", "RadiiResult", "PSEWarning"]

from .sampling import Sampler, correlation_matrix
from .analysis import monte_carlo, MonteCarloResult, clopper_pearson, calibration_factor, variance_shares
from .config import StudyConfig
from .study import run_study, load_study, StudyResult, StudyBundle

__all__ += ["Sampler", "correlation_matrix", "monte_carlo", "MonteCarloResult", "clopper_pearson",
            "calibration_factor", "variance_shares", "StudyConfig", "run_study", "load_study",
            "StudyResult", "StudyBundle"]

from . import budget, decks, distributed, export, fitting, learning, measures, memory, meshfiles, operations, output, reference, sweep, threads
from .fitting import fit_measured, FitResult

__all__ += ["budget", "decks", "distributed", "export", "fitting", "learning", "memory", "threads", "measures", "meshfiles", "operations", "output", "reference", "sweep", "fit_measured", "FitResult"]
