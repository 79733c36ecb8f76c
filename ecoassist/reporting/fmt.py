"""Number formatting shared by the HTML and PDF reports: 4 significant digits, counts as integers,
non-finite values spelled out."""

from __future__ import annotations

import math
import re
from typing import Any


def num(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if v == 0:
        return "0"
    if abs(v) >= 10 ** (digits - 1):
        return f"{v:.0f}"
    v = float(f"{v:.{digits - 1}e}")  # round first, so that 9.99996 is 10.00, not 10.000
    mag = math.floor(math.log10(abs(v)))
    if mag >= digits - 1:
        return f"{v:.0f}"
    if mag < -3:
        return sci(v, digits)
    return f"{v:.{digits - 1 - mag}f}"


def sci(v: float, digits: int = 4) -> str:
    mant, exp = f"{v:.{digits - 1}e}".split("e")
    mant = mant.rstrip("0").rstrip(".") if "." in mant else mant
    return f"{mant}e{int(exp)}"


def gnum(x: Any, digits: int = 4) -> str:
    """Up to `digits` significant digits without padding zeros: for settings and tolerances (0.8, 2, 1e-9)."""
    if x is None or isinstance(x, bool) or not isinstance(x, int | float):
        return num(x, digits)
    v = float(x)
    if not math.isfinite(v) or v == 0:
        return num(v)
    if isinstance(x, int) or (abs(v) >= 10 ** (digits - 1) and v.is_integer()):
        return str(int(v))
    if abs(v) >= 10 ** digits:
        return f"{v:.0f}"
    if abs(v) < 1e-3:
        return sci(v, digits)
    return f"{v:.{digits}g}"


def count(x: Any) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "—" if x is None else str(x)
    if not math.isfinite(v):
        return num(v)
    return str(int(round(v)))


def pct(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:+.2f} %"


def short_hash(h: Any, n: int = 16) -> str:
    return str(h)[:n] + "…" if isinstance(h, str) and len(h) > n + 1 else ("—" if h is None else str(h))


def value(x: Any) -> str:
    """Any JSON value for a key/value table."""
    if isinstance(x, float | int) and not isinstance(x, bool):
        return gnum(x)
    if isinstance(x, list | tuple):
        return ", ".join(value(v) for v in x) if x else "[]"
    if isinstance(x, dict):
        return "; ".join(f"{k}: {value(v)}" for k, v in x.items()) if x else "{}"
    return num(x) if isinstance(x, bool) or x is None else str(x)


_NUMERIC = re.compile(r"^[−+-]?(\d[\d.,]*(e[+-]?\d+)?|NaN|∞|—)( ± \S+)?( \([^)]*\))?$")


def looks_numeric(cell: str) -> bool:
    """Cells to right-align in tables (numbers, optionally with ± spread or a bracketed note)."""
    return bool(_NUMERIC.match(cell))
