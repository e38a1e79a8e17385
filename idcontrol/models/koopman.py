"""DMDc and EDMDc under their former common name (the old import path keeps working).

The concepts live apart: :mod:`idcontrol.models.dmdc` (DMDc: least squares, TLS,
forward-backward), :mod:`idcontrol.models.edmdc` (the EDMDc fit) and
:mod:`idcontrol.models.observables` (the lifting).  Everything that
``idcontrol.models.koopman`` exported is re-exported here.
"""

from __future__ import annotations

from .base import training_snapshots as _training_data  # noqa: F401  (former private name)
from .dmdc import (  # noqa: F401
                   DMDcModel,
                   DMDcOptions,
                   _check_rank,
                   _dmdc_fb,
                   _dmdc_pykoopman,
                   _dmdc_tls,
                   _import_pykoopman,
                   _lstsq_AB,
                   fit_dmdc,
)
from .edmdc import EDMDcModel, EDMDcOptions, _ridge_AB, fit_edmdc  # noqa: F401
from .observables import FeatureGroup, Lifting, build_lifting  # noqa: F401

__all__ = ["fit_dmdc", "fit_edmdc", "DMDcModel", "EDMDcModel", "DMDcOptions", "EDMDcOptions", "Lifting",
           "FeatureGroup", "build_lifting"]
