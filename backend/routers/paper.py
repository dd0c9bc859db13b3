"""``/api/paper/table1``: the paper's Table I numbers (``worker.config.paper``), for reference cells."""

from __future__ import annotations

from fastapi import APIRouter

from backend.schemas import PaperCell, PaperTableOut
from worker.config.paper import TABLE_ONE, TABLE_ONE_SOURCE

router = APIRouter(tags=["paper"])


@router.get("/api/paper/table1", response_model=PaperTableOut)
def paper_table_one() -> PaperTableOut:
    """Every cell of Table I: (cost = -return, A_f, E_mpc) per algorithm and rho_c."""
    cells = [
        PaperCell(algorithm=algorithm, rho_c=rho_c, cost=cost, A_f=a_f, E_mpc=e_mpc)
        for algorithm, row in TABLE_ONE.items()
        for rho_c, (cost, a_f, e_mpc) in row.items()
    ]
    return PaperTableOut(source=TABLE_ONE_SOURCE, cells=cells)
