"""GET /api/models: built-in, bundled and trained policies."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.deps import get_runtime
from app.runtime import Runtime
from app.schemas import ErrorOut, ModelOut

router = APIRouter(prefix="/api/models", tags=["models"])


@router.get("", response_model=list[ModelOut])
def list_models(rt: Runtime = Depends(get_runtime)) -> list[dict]:
    """Every policy a session can use; pass its `id` as `policy`."""
    return rt.models()


@router.get("/{model_id:path}", response_model=ModelOut, responses={404: {"model": ErrorOut}})
def get_model(model_id: str, rt: Runtime = Depends(get_runtime)) -> dict:
    return rt.resolve_model(model_id)
