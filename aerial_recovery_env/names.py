"""Names a user types: the nearest ones for a typo, and the table of every scenario setting
(from the field metadata the validator checks against)."""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any


def did_you_mean(name: str, choices: Any) -> str:
    """``"; did you mean X?"`` for the names in ``choices`` nearest a mistyped ``name``
    (empty when none is near)."""
    near = difflib.get_close_matches(name, list(choices), n=2, cutoff=0.6)
    return f"; did you mean {' or '.join(near)}?" if near else ""


def settings_table() -> str:
    """Every scenario setting with its unit, allowed values and default (a Markdown table,
    from the field metadata :func:`validate` checks against)."""
    from .config import Scenario

    rows = ["| setting | unit | allowed | default | meaning |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(Scenario):
        meta = f.metadata
        if not meta:
            continue
        lo, hi = meta["range"]
        allowed = (", ".join(map(repr, meta["choices"])) if meta.get("choices") is not None
                   else f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
                   + (f" x {meta['length']}" if meta.get("length") else ""))
        rows.append(f"| {f.name} | {meta['unit'] or '-'} | {allowed} | {f.default!r} | "
                    f"{' '.join(meta['doc'].split())} |")
    return "\n".join(rows)
