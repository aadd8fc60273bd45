"""Read-only state: the runtime's status and the network's description."""

from __future__ import annotations

from fastapi import APIRouter

from server.deps import ReadAuthorized, RuntimeDep

router = APIRouter(prefix="/api", tags=["status"], dependencies=[ReadAuthorized])


@router.get("/status")
def status(runtime: RuntimeDep) -> dict:
    """State, direction, model time, positions, efforts, active module, fault and loop timing."""
    return runtime.status()


@router.get("/network")
def network(runtime: RuntimeDep) -> dict:
    """Cell labels, types, modules and the conductance matrix G (sparse, nS)."""
    return runtime.network.describe()
