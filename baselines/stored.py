"""An attribute kept in an entry of one of its object's arrays (:func:`stored`), so that
the compiled pipeline's kernels and the Python read and write the same number."""

from __future__ import annotations

from typing import Any


def stored(array: str, index: int, kind: Any, doc: str) -> property:
    """A property over ``getattr(obj, array)[index]``: read as ``kind`` (``bool``, ``int``,
    ``float``), or, where ``kind`` is a tuple of names, the name at that index (and set by
    its name)."""
    if isinstance(kind, tuple):
        names = kind
        return property(lambda o: names[int(getattr(o, array)[index])],
                        lambda o, v: getattr(o, array).__setitem__(index, names.index(v)),
                        doc=doc)
    return property(lambda o: kind(getattr(o, array)[index]),
                    lambda o, v: getattr(o, array).__setitem__(index, v), doc=doc)
