"""The one base of every config table: unknown keys, inf/nan and type coercion are refused."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

__all__ = ["Table"]


class Table(BaseModel):
    """A TOML table: strict types, no extra keys, finite numbers, frozen once read."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True, frozen=True)
