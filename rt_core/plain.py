"""Values in messages for people: numpy scalars and arrays as the plain numbers and lists they hold.

``repr(np.float64(nan))`` is ``np.float64(nan)`` since numpy 2; an error that says ``got nan`` says
the same to a reader of the error. Nothing but the standard library: any layer may use it.
"""

from __future__ import annotations

from typing import Any

MAX_ITEMS = 16  # items of a list or array shown; more are elided


class _More:
    def __init__(self, n: int) -> None:
        self.n = n

    def __repr__(self) -> str:
        return f"... ({self.n} more)"


def plain(x: Any) -> Any:
    """``x`` with numpy scalars as Python numbers, arrays as (nested) lists, inside lists, tuples
    and dicts too; a long list keeps its first ``MAX_ITEMS`` items."""
    if type(x).__module__ == "numpy":
        if hasattr(x, "ndim") and getattr(x, "ndim", 0) > 0:  # an array
            if x.size > MAX_ITEMS:
                return [*plain(list(x.ravel()[:MAX_ITEMS])), _More(int(x.size) - MAX_ITEMS)]
            return x.tolist()
        if hasattr(x, "item"):
            return x.item()
        return x
    if isinstance(x, (list, tuple)) and type(x) in (list, tuple):
        items = [plain(v) for v in x[:MAX_ITEMS]]
        if len(x) > MAX_ITEMS:
            items.append(_More(len(x) - MAX_ITEMS))
        return items if isinstance(x, list) else tuple(items)
    if type(x) is dict:
        keys = list(x)[:MAX_ITEMS]
        return {plain(k): plain(x[k]) for k in keys}
    return x


def plain_repr(x: Any) -> str:
    """``repr`` of ``plain(x)``: ``nan`` for ``np.float64(nan)``, ``[1.0, 2.0]`` for an array."""
    return repr(plain(x))
