"""The value types of experiment files: strict numbers (``true`` is not 1, ``"2"`` is not 2) and
the frozen, extra-keys-forbidding base model every config section derives from."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# A number as YAML 1.1 leaves it as text: an exponent without a point or a signed exponent.
_EXPONENT = re.compile(r"[-+]?(\d[\d_]*(\.[\d_]*)?|\.\d[\d_]*)[eE][-+]?\d+")


def _number(v: Any) -> Any:
    """Refuse booleans and text where a number belongs (pydantic would read ``true`` as 1 and
    ``"2"`` as 2); ``1e6``, text to PyYAML, is the number it spells."""
    if isinstance(v, bool):
        raise ValueError(f"expected a number, got {str(v).lower()}")
    if isinstance(v, str):
        text = v.strip()
        if _EXPONENT.fullmatch(text):
            return float(text)
        try:
            x = float(text)
        except ValueError:
            raise ValueError(f"expected a number, got the text {v!r}") from None
        if not math.isfinite(x):
            raise ValueError(f"{text} is not a finite number")
        raise ValueError(f"expected a number, got the text {v!r} (a quoted number; drop the quotes)")
    return v


Float = Annotated[float, BeforeValidator(_number)]
Int = Annotated[int, BeforeValidator(_number)]
Probability = Annotated[Float, Field(ge=0.0, le=1.0)]
PositiveInt = Annotated[Int, Field(gt=0)]
