"""Building blocks of helilab's typed configuration (pydantic v2).

Every model refuses unknown keys and non-finite numbers (NaN, +-inf) unless a field says
otherwise; numbers are in the units of the configuration files (seconds, hertz, display units:
degrees for angles, metres for lengths, the inputs' own units).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

#: a vehicle, fleet or experiment name
Name = Annotated[str, StringConstraints(pattern=r"^[A-Za-z][A-Za-z0-9_-]*$", max_length=64)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Vector = Annotated[list[float], Field(min_length=1)]
Matrix = Annotated[list[Annotated[list[float], Field(min_length=1)]], Field(min_length=1)]


class Spec(BaseModel):
    """Base of every configuration section: unknown keys and NaN/inf refused, fields keep their order."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              arbitrary_types_allowed=False)
