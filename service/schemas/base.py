"""StrictModel, the base of every request body: a field the model does not declare, and a NaN or an infinity in
any number, are refused with a 422 that names them."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
