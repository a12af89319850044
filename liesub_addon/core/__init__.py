"""LieSub core: log-exponential subdivision of rigid-body motions (pure numpy).

Nothing here imports Blender. Public names::

    from liesub_addon.core import subdivide, subdivide_params, get_scheme, Scheme
    from liesub_addon.core import analysis
    from liesub_addon.core import refine_keys, refine_many, resample, path_differences
    from liesub_addon.core import resampled_differences
    from liesub_addon.core import fit_controls, fit_many, FitCancelled, find_impacts
    from liesub_addon.core import FitResult, FitPiece
    from liesub_addon.core import noise_level, Noise
"""

from . import groups
from .fit import (
    FitCancelled,
    FitPiece,
    FitResult,
    Noise,
    find_impacts,
    fit_controls,
    fit_many,
    noise_level,
)
from .keys import KeysError, RefinedKeys, refine_keys, refine_many
from .paths import path_differences, resample, resampled_differences
from .schemes import Scheme, get_scheme, scheme_names
from .subdivide import subdivide, subdivide_params

__all__ = [
    "FitCancelled",
    "FitPiece",
    "FitResult",
    "find_impacts",
    "fit_controls",
    "fit_many",
    "KeysError",
    "Noise",
    "RefinedKeys",
    "Scheme",
    "analysis",
    "get_scheme",
    "groups",
    "noise_level",
    "path_differences",
    "refine_keys",
    "refine_many",
    "resample",
    "resampled_differences",
    "scheme_names",
    "subdivide",
    "subdivide_params",
]


def __getattr__(name):
    # ``analysis`` is imported on first use, so that ``python -m liesub_addon.core.analysis``
    # does not find the module already imported.
    if name == "analysis":
        import importlib

        return importlib.import_module(".analysis", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
