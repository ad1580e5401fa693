"""Scene section ``[reduced]``: parameters of the reduced models (see lcewarp/reduced)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class ReducedSection(BaseModel):
    """Parameters of model = "analytic" and model = "discrete" (ignored by model = "fem")."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
