"""Cross references to the package's re-exports resolve to the object's own page.

``kornia_tpose.models.PoseRegressor`` is documented where it is defined
(``kornia_tpose.models.regressor.PoseRegressor``); a reference (or a type hint) that
names it by the package it is re-exported from resolves there too. Also attributes and
methods of such classes (``kornia_tpose.models.OutputLayout.spin``).
"""

from __future__ import annotations

import importlib


def _canonical(target: str) -> str | None:
    """The defining module's dotted name of ``target`` (``None`` if it does not import)."""
    parts = target.split(".")
    for split in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        rest = parts[split:]
        try:
            for i, name in enumerate(rest):
                obj = getattr(obj, name)
                if isinstance(obj, type) or callable(obj):
                    module = getattr(obj, "__module__", None)
                    qualname = getattr(obj, "__qualname__", None)
                    if module and qualname:
                        return ".".join([module, qualname, *rest[i + 1:]])
        except AttributeError:
            return None
        return None
    return None


def _resolve(app, env, node, contnode):  # noqa: ANN001, ANN202
    target = node.get("reftarget", "")
    if node.get("refdomain") != "py" or not target.startswith("kornia_tpose."):
        return None
    canonical = _canonical(target)
    if canonical is None or canonical == target:
        return None
    domain = env.get_domain("py")
    for reftype in (node["reftype"], "obj"):
        found = domain.resolve_xref(env, node["refdoc"], app.builder, reftype, canonical,
                                    node, contnode)
        if found is not None:
            return found
    return None


def setup(app):  # noqa: ANN001, ANN201
    app.connect("missing-reference", _resolve)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
