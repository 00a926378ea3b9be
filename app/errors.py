"""HTTP errors with a message a person can act on; 422s use FastAPI's own shape (loc, msg, type)."""

from __future__ import annotations

from fastapi import HTTPException


def field_error(field: str, message: str, where: str = "body") -> HTTPException:
    """A 422 naming the field and the reason, shaped like FastAPI's validation errors."""
    return HTTPException(422, detail=[{"loc": [where, field], "msg": message, "type": "value_error"}])
