"""The workflow configuration: the schema, its defaults, one-line errors, and the clip tables.

The schema (``workflow/schemas/config.schema.yaml``) is the single description of every key and
the ONE source of defaults: the workflow (``common.smk``) and every CLI fill a config, or one of
its sections, with :func:`fill_defaults` / :func:`section`, and the dataclasses that carry a
section (:class:`marinesnow.train.config.TrainConfig`, the enhancement methods' settings) take
their defaults from here. :func:`check_config` reports the first problem as
``<config file>: key 'a.b.c': <reason>``.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import json
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import jsonschema
import yaml

from .clips.timecode import parse_time
from .errors import UserError

#: the config's JSON schema (a workflow file: this package is installed editable from the repository)
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"

#: config section -> clip kind (the folder under results/clips/)
CLIP_SECTIONS = {"clean_clips": "clean", "snow_clips": "snow", "eval_sequences": "eval"}
VIDEO_SUFFIXES = (".mkv", ".mp4", ".mov", ".avi", ".m4v", ".webm", ".ts", ".mts")


@dataclass(frozen=True)
class Clip:
    """One configured clip: its kind (clean | snow | eval), id, recording and exact times."""

    kind: str
    id: str
    recording: str
    path: str
    fps: float | None
    start: Fraction
    end: Fraction
    patches: object = None

    @property
    def stem(self) -> str:
        """Output path stem under results/, e.g. ``results/clips/clean/survey_a``."""
        return f"results/clips/{self.kind}/{self.id}"


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last
    silently, so a second ``metrics:`` would quietly replace the first)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_yaml(path: str | Path) -> dict:
    """A YAML mapping; a syntax error or a duplicate key is a :class:`UserError` naming ``file:line``."""
    path = Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except FileNotFoundError:
        raise UserError(path, "does not exist") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else path
        raise UserError(where, f"is not valid YAML ({getattr(err, 'problem', err)})") from None
    if not isinstance(data, dict):
        raise UserError(path, "must be a mapping of keys to values")
    return data


@functools.cache
def _schema_text() -> str:
    return SCHEMA_PATH.read_text()


def schema() -> dict:
    """The config schema (a fresh copy: callers may change it)."""
    return yaml.safe_load(_schema_text())


def _with_defaults(cls):
    """A validator class that also fills in every ``default`` of ``properties`` it passes
    (jsonschema's documented recipe, as ``snakemake.utils.validate`` does)."""
    validate_properties = cls.VALIDATORS["properties"]

    def fill(validator, properties, instance, sch):
        if isinstance(instance, dict):
            for name, sub in properties.items():
                if isinstance(sub, dict) and "default" in sub:
                    instance.setdefault(name, copy.deepcopy(sub["default"]))
        yield from validate_properties(validator, properties, instance, sch)

    return jsonschema.validators.extend(cls, {"properties": fill})


_Filler = _with_defaults(jsonschema.Draft202012Validator)


def _check(instance, sub: dict, where: str, prefix: list) -> None:
    err = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(sub).iter_errors(instance))
    if err is not None:
        path = prefix + list(err.absolute_path)
        if err.validator == "propertyNames":
            path = path + [err.instance]
        raise UserError(where, f"key '{_key(path)}': {reason(err)}")


def fill_defaults(config: dict, where: str = "config") -> dict:
    """Validate ``config`` (changed in place and returned) and fill in the schema's defaults."""
    sch = schema()
    _check(config, sch, where, [])
    _Filler(sch).validate(config)
    return config


def sub_schema(*keys: str) -> dict:
    """The schema of ``config[keys[0]][keys[1]]...`` (``$defs`` kept, for its references)."""
    sch = schema()
    sub = sch
    for k in keys:
        sub = sub["$defs"][k] if k.startswith("#") else sub["properties"][k]
    return {**sub, "$defs": sch.get("$defs", {})}


def section(name: str, values: dict | None = None, where: str | None = None) -> dict:
    """The config section ``name``: ``values`` (not changed) validated, the defaults filled in.

    ``section("train")`` is the default training recipe, exactly what the workflow runs
    when the config does not set a key.
    """
    values = copy.deepcopy(values) if values is not None else {}
    sub = sub_schema(name)
    _check(values, sub, where or "config", [name])
    _Filler(sub).validate(values)
    return values


def defaults_of(sub: dict) -> dict:
    """``{key: default}`` of the properties of a (sub-)schema that have one."""
    return {k: copy.deepcopy(v["default"]) for k, v in sub.get("properties", {}).items()
            if isinstance(v, dict) and "default" in v}


def _key(path) -> str:
    return ".".join(str(p) for p in path) or "(top level)"


def reason(err: jsonschema.ValidationError) -> str:
    """One line saying why a value is not valid (for a key the caller names)."""
    v = err.validator
    if v == "additionalProperties":
        extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
        return f"unknown key(s) {', '.join(map(repr, extra))} (allowed: {', '.join(err.schema.get('properties', {}))})"
    if v == "required":
        return err.message.replace(" is a required property", " is required")
    if v == "not" and err.schema.get("description"):
        return f"{err.instance!r} is not valid: expected {err.schema['description']}"
    if v == "oneOf" and err.schema.get("description"):
        return f"{err.instance!r} is not valid: expected {err.schema['description']}"
    if v == "propertyNames":
        return f"{err.instance!r} is not a valid id (letters, digits, _ . -; must not start with a symbol)"
    if v == "pattern":
        return f"{err.instance!r} has the wrong form"
    return err.message


def check_config(config: dict, schema_path: str | Path | None = None, source: str = "config") -> None:
    """Raise :class:`UserError` ``<source>: key 'x.y': <reason>`` for the first problem found.

    Checks the JSON schema first, then what a schema cannot say: clips name recordings that
    exist, times parse and ``start < end``, frame folders have an fps.
    """
    sch = yaml.safe_load(Path(schema_path).read_text()) if schema_path is not None else schema()
    validator = jsonschema.Draft202012Validator(sch)
    err = jsonschema.exceptions.best_match(validator.iter_errors(config))
    if err is not None:
        # For oneOf/anyOf the deepest context error is usually the useful one.
        path = list(err.absolute_path)
        if err.validator == "propertyNames":
            path = path + [err.instance]
        raise UserError(source, f"key '{_key(path)}': {reason(err)}")
    recordings = config.get("recordings", {})
    for rid, rec in recordings.items():
        p = Path(rec["path"])
        if p.suffix.lower() not in VIDEO_SUFFIXES and "fps" not in rec and (p.is_dir() or not p.suffix):
            raise UserError(source, f"key 'recordings.{rid}': a folder of frames needs 'fps'")
    for section in CLIP_SECTIONS:
        for cid, clip in (config.get(section) or {}).items():
            key = f"{section}.{cid}"
            if clip["recording"] not in recordings:
                raise UserError(source, f"key '{key}.recording': unknown recording {clip['recording']!r} "
                                        f"(known: {', '.join(recordings) or 'none'})")
            try:
                start, end = parse_time(clip["start"]), parse_time(clip["end"])
            except ValueError as e:
                raise UserError(source, f"key '{key}': {e}") from None
            if start >= end:
                raise UserError(source, f"key '{key}': start {clip['start']} is not before end {clip['end']}")


def clips(config: dict) -> list[Clip]:
    """Every configured clip, in config order (clean, snow, eval)."""
    out = []
    for section, kind in CLIP_SECTIONS.items():
        for cid, c in (config.get(section) or {}).items():
            rec = config["recordings"][c["recording"]]
            out.append(Clip(kind, cid, c["recording"], rec["path"], rec.get("fps"),
                            parse_time(c["start"]), parse_time(c["end"]), c.get("patches")))
    return out


def config_hash(config: dict) -> str:
    """sha256 of the config as canonical JSON: the same settings give the same hash."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


# ------------------------------------------------------------------ plan-time checks


def simulated_recordings(config: dict) -> set[str]:
    """Recording ids whose file the workflow renders itself (``simulate.out_dir/NAME/...``):
    they need not exist when the workflow starts."""
    sim = config.get("simulate") or {}
    sim_dir = Path(sim.get("out_dir", "resources/demo"))
    names = set(sim.get("recordings") or {})
    return {rid for rid, rec in (config.get("recordings") or {}).items()
            if Path(rec["path"]).parent.parent == sim_dir and Path(rec["path"]).parent.name in names}


def _probe_cached(path: Path, fps, cache: dict) -> dict:
    """``{duration, width, height}`` of a recording, from ``cache`` when its path, size, mtime
    (and for a folder, its file count) are unchanged; probing an hours-long video reads only its
    header, but a frame folder opens every image's header, so the cache matters there."""
    from .clips.video import probe

    st = path.stat()
    count = sum(1 for _ in path.iterdir()) if path.is_dir() else 0
    key = f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{count}|{fps}"
    if key not in cache:
        info = probe(path, fps)
        cache[key] = {"duration": info.duration, "width": info.width, "height": info.height,
                      "fps": str(info.fps)}
    return cache[key]


def check_plan(config: dict, source: str = "config", cache_path: str | Path | None = None) -> None:
    """What a dry run can know beyond the schema, as one :class:`UserError` line naming the key:
    every recording path exists (unless the workflow renders it), every clip lies within its
    recording, patch boxes lie inside the frame, holdout ids name configured clips.
    Recordings are probed once and remembered in ``cache_path`` (JSON) by path, size and mtime."""
    cache_path = Path(cache_path) if cache_path is not None else None
    cache = {}
    if cache_path is not None and cache_path.is_file():
        with contextlib.suppress(ValueError, OSError):
            cache = json.loads(cache_path.read_text())
    before = dict(cache)
    simulated = simulated_recordings(config)
    infos = {}
    for rid, rec in (config.get("recordings") or {}).items():
        if rid in simulated:
            continue
        p = Path(rec["path"])
        if not p.exists():
            raise UserError(source, f"key 'recordings.{rid}.path': {p} does not exist")
        try:
            infos[rid] = _probe_cached(p, rec.get("fps"), cache)
        except UserError as err:
            raise UserError(source, f"key 'recordings.{rid}.path': {err}") from None
    if cache_path is not None and cache != before:
        with contextlib.suppress(OSError, UserError):
            from .outputs import write_json

            write_json(cache_path, cache)
    for c in clips(config):
        info = infos.get(c.recording)
        if info is None:
            continue
        key = f"{[s for s, k in CLIP_SECTIONS.items() if k == c.kind][0]}.{c.id}"
        half = Fraction(1, 2) / Fraction(info["fps"])
        if c.end > Fraction(repr(info["duration"])) + half:
            raise UserError(source, f"key '{key}.end': {float(c.end):g} s is past the end of recording "
                                    f"{c.recording!r} ({info['duration']:g} s)")
        if isinstance(c.patches, list):
            for i, (x, y, w, h) in enumerate(c.patches):
                if x + w > info["width"] or y + h > info["height"]:
                    raise UserError(source, f"key '{key}.patches.{i}': box [{x}, {y}, {w}, {h}] is outside the "
                                            f"{info['width']}x{info['height']} frame of {c.recording!r}")
        if c.kind == "eval":
            boxes, where = keep_boxes(config, c.id)
            for i, (x, y, w, h) in enumerate(boxes):
                if w == 0 or h == 0:
                    raise UserError(source, f"key '{where}.{i}': box [{x}, {y}, {w}, {h}] has no area")
                if x + w > info["width"] or y + h > info["height"]:
                    raise UserError(source, f"key '{where}.{i}': box [{x}, {y}, {w}, {h}] is outside the "
                                            f"{info['width']}x{info['height']} frame of {c.recording!r}")
    _check_holdout(config, source)


def keep_boxes(config: dict, sequence: str) -> tuple[list[list[int]], str]:
    """The overlay boxes every method leaves alone on evaluation sequence ``sequence`` and the key
    they come from: its own ``eval_sequences.<id>.keep`` when set (``[]`` included), else
    ``enhance.keep``."""
    own = ((config.get("eval_sequences") or {}).get(sequence) or {}).get("keep")
    if own is not None:
        return [list(b) for b in own], f"eval_sequences.{sequence}.keep"
    return [list(b) for b in ((config.get("enhance") or {}).get("keep") or [])], "enhance.keep"


def _check_holdout(config: dict, source: str) -> None:
    hold = ((config.get("dataset") or {}).get("holdout")) or {}
    for kind, section in (("clean", "clean_clips"), ("masks", "snow_clips")):
        known = set(config.get(section) or {})
        for i, cid in enumerate(hold.get(kind) or []):
            if str(cid).split("/")[0] not in known:
                raise UserError(source, f"key 'dataset.holdout.{kind}.{i}': {cid!r} is not one of the {section} "
                                        f"({', '.join(sorted(known)) or 'none'})")
