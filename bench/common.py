"""What the benchmark's modules share: the sizes, the targets' limits and number formatting."""

from __future__ import annotations

from pathlib import Path

DEFAULT_SIZES = (15, 25, 45, 70, 100)
QUICK_SIZES = (7, 9)
REFERENCE_N = 45  # the reference scene of the reference scene (docs/folding.md)
DT = 1.0 / 240.0  # simulator step, s
ROOT = Path(__file__).resolve().parents[1]
DOCS_DIR = ROOT / "docs" / "generated"

PINV_LIMIT_MS = 0.5
CONSTRAINED_LIMIT_MS = 1.0
SIM_FRACTION_LIMIT = 0.10
NAIVE_SPEEDUP_LIMIT = 5.0
AGREEMENT_LIMIT = 1e-9
LINEAR_SIZES = (25, 100)
MEMORY_LIMIT_MB = 300.0
ARMS_LIMIT_MS = 3.0  # the reference 60 arms' answers on one tick at the reference size
BANDIT_RATIO_LIMIT = 1.5  # the bandit's tick over one model's (the models page's goal)
MEMORY_N = 100
REFERENCE_SOLVERS = ("quadprog", "daqp")  # exact active-set solvers: the constrained QP's reference answer


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _sci(value: float | None) -> str:
    return "-" if value is None else f"{value:.1e}"


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f} %"
