"""PSE Variation engine: parametric space envelope, influence zones, variants.

numpy + scipy only; never imports bpy. Lengths are millimetres throughout.
"""

from .envelope.volume import Envelope
from .geometry.mesh import check_mesh, face_areas, vertex_normals
from .geometry.orientation import orientation_report
from .geometry.parts import hinge_plate
from .version import __version__ as __version__

__all__ = [
    "Envelope",
    "check_mesh",
    "face_areas",
    "vertex_normals",
    "orientation_report",
    "hinge_plate",
]

from .zones.radii import PSEWarning, RadiiResult, eta_table, resolve_frozen, solve_radii
from .zones.tolerance import Limits, Tolerance, deformation_matrix, deviations, unit_normals

__all__ += ["Tolerance", "Limits", "deformation_matrix", "deviations", "unit_normals",
            "solve_radii", "eta_table", "resolve_frozen", "RadiiResult", "PSEWarning"]

from .analysis.monte_carlo import MonteCarloResult, calibration_factor, clopper_pearson, monte_carlo, variance_shares
from .sampling.sampler import Sampler, correlation_matrix
from .study.config import StudyConfig
from .study.pipeline import StudyBundle, StudyResult, load_study, run_study

__all__ += ["Sampler", "correlation_matrix", "monte_carlo", "MonteCarloResult", "clopper_pearson",
            "calibration_factor", "variance_shares", "StudyConfig", "run_study", "load_study",
            "StudyResult", "StudyBundle"]

from . import reference
from .analysis import cluster as distributed
from .geometry import abaqus_deck, deck_checks, decks
from .geometry import mesh_files as meshfiles
from .reference import measures
from .runtime import budget, interrupts, memory, threads
from .sampling import learned as learning
from .sampling import operations
from .study import export
from .study import folders as output
from .validation import fitting, sweep
from .validation.fitting import FitResult, fit_measured

__all__ += ["abaqus_deck", "budget", "deck_checks", "decks", "interrupts", "distributed", "export", "fitting", "learning", "memory", "threads", "measures", "meshfiles", "operations", "output", "reference", "sweep", "fit_measured", "FitResult"]

from . import assembly

__all__ += ["assembly"]
