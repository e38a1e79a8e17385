"""Model structures with a parameter vector: moved to :mod:`idcontrol.models.parametric`.

The controllers build on them (the NMPC's NLP takes a family's coefficients as
parameters), so they live a layer below; this module keeps the old import path.
"""

from __future__ import annotations

from ..models.parametric import (
                                 FixedFamily,
                                 LinearFamily,
                                 ModelFamily,
                                 ParametricModel,
                                 SINDyCFamily,
                                 as_parametric,
                                 family_of,
)

__all__ = ["ModelFamily", "LinearFamily", "SINDyCFamily", "FixedFamily", "ParametricModel", "family_of",
           "as_parametric"]
