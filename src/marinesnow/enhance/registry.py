"""The enhancement methods by kind: their settings (checked and completed by the config schema's
``$defs.methods``, the one description of each kind's keys and defaults) and their factories.

``none`` (the input), ``median_spatial``, ``median_adaptive``, ``median_temporal`` (the
classical baselines), ``model`` (a BVI-Mamba checkpoint, run tile by tile) and ``external``
(any command, e.g. BEM, which we do not ship; run by :func:`marinesnow.enhance.sequence.run_external`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import jsonschema

from .. import config as msconfig
from ..errors import UserError
from . import baselines
from .method import Method


def kinds() -> list[str]:
    """Every method kind, in the schema's order."""
    return list(msconfig.schema()["$defs"]["methods"])


def method_settings(name: str, spec: dict, where: str | None = None) -> dict:
    """``spec`` (not changed) checked against its kind's schema, with the defaults filled in and
    ``kind`` set. A bad setting raises :class:`UserError` naming ``where.<key>`` (default
    ``enhance.methods.<name>``)."""
    where = where or f"enhance.methods.{name}"
    spec = copy.deepcopy(dict(spec))
    kind = spec.setdefault("kind", name)
    sch = msconfig.schema()
    if kind not in sch["$defs"]["methods"]:
        raise UserError(f"{where}.kind", f"unknown method kind {kind!r} (known: {', '.join(kinds())})")
    sub = {**sch["$defs"]["methods"][kind], "$defs": sch["$defs"]}
    err = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(sub).iter_errors(spec))
    if err is not None:
        key = ".".join(str(p) for p in err.absolute_path)
        sep = " " if where.startswith("--") else "."  # --set k, or enhance.methods.m.k
        raise UserError(f"{where}{sep}{key}" if key else where, msconfig.reason(err))
    for k, v in msconfig.defaults_of(sub).items():
        spec.setdefault(k, v)
    if kind == "model" and spec["overlap"] >= spec["tile"]:
        sep = " " if where.startswith("--") else "."
        raise UserError(f"{where}{sep}overlap", f"{spec['overlap']} must be smaller than the tile ({spec['tile']})")
    return spec


def _none(_name: str, _spec: dict) -> Method:
    return Method(_name, 1, lambda w: w[len(w) // 2])


def _median_spatial(name: str, spec: dict) -> Method:
    k = spec["k"]
    return Method(name, 1, lambda w: baselines.median_spatial(w[0], k))


def _median_adaptive(name: str, spec: dict) -> Method:
    max_k = spec["max_k"]
    return Method(name, 1, lambda w: baselines.median_adaptive(w[0], max_k))


def _median_temporal(name: str, spec: dict) -> Method:
    k = spec["k"]
    return Method(name, spec["frames"], lambda w: baselines.median_temporal(w, k))


def _model(name: str, spec: dict) -> Method:
    from .model import model_method  # torch and the model: only for this kind

    return model_method(name, spec)


#: kind -> factory(name, settings) of a frame-window method (``external`` runs a whole video)
FACTORIES: dict[str, Callable[[str, dict], Method]] = {
    "none": _none, "median_spatial": _median_spatial, "median_adaptive": _median_adaptive,
    "median_temporal": _median_temporal, "model": _model,
}


def make_method(name: str, spec: dict, where: str | None = None) -> Method:
    """The method ``name`` from its settings (``kind`` defaults to the name)."""
    spec = method_settings(name, spec, where)
    if spec["kind"] not in FACTORIES:
        raise UserError(where or f"enhance.methods.{name}", f"kind {spec['kind']!r} runs a whole video, "
                                                            "not frame windows (see enhance_sequence)")
    return FACTORIES[spec["kind"]](name, spec)
