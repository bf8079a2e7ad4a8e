"""What every section of the scenario shares: the error type, the strict base model, the vector types."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict

Vec3 = tuple[float, float, float]


def _normalised(v: Vec3) -> Vec3:
    """The unit vector along v (a field that states a direction); v must be non-zero."""
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise ValueError("must be a non-zero 3-vector")
    return (v[0] / n, v[1] / n, v[2] / n)


#: a direction: any non-zero 3-vector in the YAML, stored normalised
UnitVec3 = Annotated[Vec3, AfterValidator(_normalised)]


class ConfigError(Exception):
    """Bad user input: the message is one line naming the file, the field and what was expected."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
