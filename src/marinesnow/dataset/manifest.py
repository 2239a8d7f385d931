"""The paired-dataset manifest: a seeded composition plan, one row per (snowy, clean) pair.

Planning needs clip metadata only (frame counts, sizes), never pixels, so the paper-scale
manifest (300 training and 10 test sequences, 83,000+ pairs) is built in well under a second.

Outputs (all written atomically):

* ``manifest.parquet``: one row per pair: ``split, sequence, frame, clean_clip,
  clean_frame, mask, mask_frame, dx, dy``. ``frame`` is the index within the sequence,
  ``clean_frame`` (t') and ``mask_frame`` (t) index frames of the clean clip and of the mask.
* ``sequences.parquet``: one row per sequence with everything needed to recompute its
  frames (starts, mask length, continuation, offset, size, length).
* ``summary.json``: counts, sizes, the config hash and the sha256 of both tables.

Seeding: sequence ``k`` of split ``s`` draws from ``SeedSequence([seed, s, k])``, so the
same config and seed give a byte-identical manifest, and adding sequences to a split leaves
the earlier ones unchanged.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence as Seq
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import section
from ..errors import UserError
from ..outputs import atomic_output, write_json
from .compose import CONTINUATIONS, ClipMeta, SequencePlan, plan_sequence

SPLITS = ("train", "test")

PAIR_SCHEMA = pa.schema([
    ("split", pa.string()),
    ("sequence", pa.int32()),
    ("frame", pa.int32()),
    ("clean_clip", pa.string()),
    ("clean_frame", pa.int32()),
    ("mask", pa.string()),
    ("mask_frame", pa.int32()),
    ("dx", pa.int32()),
    ("dy", pa.int32()),
])

SEQUENCE_SCHEMA = pa.schema([
    ("sequence", pa.int32()),
    ("split", pa.string()),
    ("clean_clip", pa.string()),
    ("clean_start", pa.int32()),
    ("mask", pa.string()),
    ("mask_start", pa.int32()),
    ("mask_length", pa.int32()),
    ("continuation", pa.string()),
    ("dx", pa.int32()),
    ("dy", pa.int32()),
    ("width", pa.int32()),
    ("height", pa.int32()),
    ("length", pa.int32()),
])


def mask_id(clip_id: str, index: int) -> str:
    """The id of patch ``index`` of snow clip ``clip_id``: ``"<clip>/p<index>"``."""
    return f"{clip_id}/p{index}"


@dataclass(frozen=True)
class DatasetSpec:
    """The dataset section of the config, checked. See the schema for each key."""

    seed: int
    sequences: dict = field(default_factory=dict)  # split -> number of sequences
    lengths: dict = field(default_factory=dict)  # split -> frames per sequence
    continuation: str = "pingpong"
    holdout_clean: tuple = ()
    holdout_masks: tuple = ()

    @classmethod
    def from_config(cls, dataset: dict, seed: int, where: str = "dataset") -> DatasetSpec:
        """Build from the ``dataset:`` config section (missing keys: the schema's defaults)."""
        dataset = section("dataset", dataset, where)
        splits = dataset.get("splits") or {}
        seqs, lengths = {}, {}
        for s in SPLITS:
            d = splits.get(s) or {}
            seqs[s] = int(d.get("sequences", 0))
            lengths[s] = int(d.get("length", 1))
            if seqs[s] < 0 or lengths[s] < 1:
                raise UserError(where, f"key 'splits.{s}': sequences must be >= 0 and length >= 1")
        cont = dataset.get("mask_continuation", "pingpong")
        if cont not in CONTINUATIONS:
            raise UserError(where, f"key 'mask_continuation': {cont!r} is not one of {', '.join(CONTINUATIONS)}")
        hold = dataset.get("holdout") or {}
        s = dataset.get("seed")
        return cls(int(seed if s is None else s), seqs, lengths, cont,
                   tuple(hold.get("clean") or ()), tuple(hold.get("masks") or ()))


def _pools(clean: Seq[ClipMeta], masks: Seq[ClipMeta], spec: DatasetSpec, where: str):
    """Per split, the clean clips and masks it may draw from (holdout clips only for test)."""
    clean_ids = {c.id for c in clean}
    for cid in spec.holdout_clean:
        if cid not in clean_ids:
            raise UserError(where, f"key 'holdout.clean': {cid!r} is not a clean clip "
                                   f"(known: {', '.join(sorted(clean_ids)) or 'none'})")

    def held_mask(m: ClipMeta) -> bool:
        return m.id in spec.holdout_masks or m.id.rsplit("/", 1)[0] in spec.holdout_masks

    known = {m.id for m in masks} | {m.id.rsplit("/", 1)[0] for m in masks}
    for mid in spec.holdout_masks:
        if mid not in known:
            raise UserError(where, f"key 'holdout.masks': {mid!r} is neither a snow clip nor a mask "
                                   f"(known: {', '.join(sorted(known)) or 'none'})")
    pools = {}
    for split in SPLITS:
        test = split == "test"
        cl = [c for c in clean if (c.id in spec.holdout_clean) == test] if spec.holdout_clean else list(clean)
        ms = [m for m in masks if held_mask(m) == test] if spec.holdout_masks else list(masks)
        pools[split] = (cl, ms)
    return pools


def plan_dataset(clean: Seq[ClipMeta], masks: Seq[ClipMeta], spec: DatasetSpec,
                 where: str = "dataset") -> list[tuple[str, SequencePlan]]:
    """Every sequence of every split, in order (train first), as ``(split, plan)``.

    Raises :class:`UserError` naming ``where`` when a split cannot be drawn (no clips, clips
    too short or too small, unknown holdout ids).
    """
    pools = _pools(clean, masks, spec, where)
    out = []
    for si, split in enumerate(SPLITS):
        cl, ms = pools[split]
        n = spec.sequences[split]
        if n == 0:
            continue
        if not cl or not ms:
            kind = "clean clips" if not cl else "masks"
            raise UserError(where, f"the {split} split has no {kind} to draw from (check 'holdout' and the clip sections)")
        for k in range(n):
            rng = np.random.default_rng(np.random.SeedSequence([spec.seed, si, k]))
            try:
                out.append((split, plan_sequence(rng, cl, ms, spec.lengths[split], spec.continuation)))
            except ValueError as err:
                raise UserError(where, f"key 'splits.{split}': {err}") from None
    return out


def manifest_tables(plans: Seq[tuple[str, SequencePlan]]) -> tuple[pa.Table, pa.Table]:
    """The pair table (one row per pair) and the sequence table, from :func:`plan_dataset`."""
    cols = {k: [] for k in PAIR_SCHEMA.names}
    seq_rows = {k: [] for k in SEQUENCE_SCHEMA.names}
    for sid, (split, p) in enumerate(plans):
        j = np.arange(p.length, dtype=np.int32)
        cols["split"].append(np.full(p.length, split, dtype=object))
        cols["sequence"].append(np.full(p.length, sid, np.int32))
        cols["frame"].append(j)
        cols["clean_clip"].append(np.full(p.length, p.clean_clip, dtype=object))
        cols["clean_frame"].append((p.clean_start + j).astype(np.int32))
        cols["mask"].append(np.full(p.length, p.mask, dtype=object))
        cols["mask_frame"].append(np.asarray(p.mask_frames(j), np.int32))
        cols["dx"].append(np.full(p.length, p.dx, np.int32))
        cols["dy"].append(np.full(p.length, p.dy, np.int32))
        row = asdict(p) | {"sequence": sid, "split": split}
        for k in SEQUENCE_SCHEMA.names:
            seq_rows[k].append(row[k])
    arrays = []
    for f in PAIR_SCHEMA:
        parts = cols[f.name]
        data = np.concatenate(parts) if parts else np.array([], object if f.type == pa.string() else np.int32)
        arrays.append(pa.array(data, type=f.type))
    pairs = pa.Table.from_arrays(arrays, schema=PAIR_SCHEMA)
    seqs = pa.Table.from_pydict(seq_rows, schema=SEQUENCE_SCHEMA)
    return pairs, seqs


def write_table(table: pa.Table, path: str | Path) -> str:
    """Write Parquet atomically and deterministically; return the file's sha256."""
    with atomic_output(path) as tmp:
        # Fixed writer settings: the same table gives the same bytes.
        pq.write_table(table, tmp, compression="zstd", compression_level=3, use_dictionary=True,
                       write_statistics=True, row_group_size=1 << 20)
        digest = hashlib.sha256(Path(tmp).read_bytes()).hexdigest()
    return digest


def spec_hash(clean: Seq[ClipMeta], masks: Seq[ClipMeta], spec: DatasetSpec) -> str:
    """sha256 of everything the manifest depends on: the dataset spec and the clip metadata."""
    blob = json.dumps({"spec": asdict(spec), "clean": [asdict(c) for c in clean],
                       "masks": [asdict(m) for m in masks]}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def summarize(plans: Seq[tuple[str, SequencePlan]], clean: Seq[ClipMeta], masks: Seq[ClipMeta],
              spec: DatasetSpec) -> dict:
    """Counts per split, pair sizes, clips used and the config hash (no file hashes yet)."""
    splits = {}
    for split in SPLITS:
        ps = [p for s, p in plans if s == split]
        splits[split] = {
            "sequences": len(ps),
            "pairs": int(sum(p.length for p in ps)),
            "sequence_length": spec.lengths[split],
            "sizes": sorted({f"{p.width}x{p.height}" for p in ps}),
            "clean_clips": sorted({p.clean_clip for p in ps}),
            "masks": sorted({p.mask for p in ps}),
        }
    tr, te = splits["train"], splits["test"]
    return {
        "splits": splits,
        "pairs": tr["pairs"] + te["pairs"],
        "sequences": tr["sequences"] + te["sequences"],
        "disjoint": {"clean": not set(tr["clean_clips"]) & set(te["clean_clips"]),
                     "masks": not set(tr["masks"]) & set(te["masks"])},
        "mask_continuation": spec.continuation,
        "seed": spec.seed,
        "config_hash": spec_hash(clean, masks, spec),
        "clean_clips": {c.id: asdict(c) for c in clean},
        "mask_sequences": {m.id: asdict(m) for m in masks},
    }


def build_manifest(clean: Seq[ClipMeta], masks: Seq[ClipMeta], spec: DatasetSpec, pairs_path, sequences_path,
                   summary_path, extra: dict | None = None, where: str = "dataset") -> dict:
    """Plan, write the two tables and the summary JSON; return the summary.

    ``extra`` is merged into the summary (e.g. where the frame stores and masks live, mask
    statistics); it does not enter the manifest or its hash.
    """
    plans = plan_dataset(clean, masks, spec, where)
    pairs, seqs = manifest_tables(plans)
    summary = summarize(plans, clean, masks, spec)
    summary["manifest"] = {"path": str(pairs_path), "sha256": write_table(pairs, pairs_path), "rows": pairs.num_rows}
    summary["sequence_table"] = {"path": str(sequences_path), "sha256": write_table(seqs, sequences_path),
                                 "rows": seqs.num_rows}
    summary.update(extra or {})
    write_json(summary_path, summary)
    return summary


def clean_meta_from_sidecar(clip_id: str, sidecar: dict) -> ClipMeta:
    """A clean clip's :class:`ClipMeta` from its clip sidecar JSON."""
    return ClipMeta(clip_id, int(sidecar["frame_count"]), int(sidecar["width"]), int(sidecar["height"]))


def mask_metas_from_info(clip_id: str, info: dict) -> list[ClipMeta]:
    """The masks of one snow clip (one per patch) from the masks stage's JSON."""
    n = int(info["frame_count"])
    return [ClipMeta(mask_id(clip_id, i), n, int(p["box"][2]), int(p["box"][3]))
            for i, p in enumerate(info["patches"])]


def build_dataset_manifest(clean_sidecars: dict, mask_infos: dict, dataset_cfg: dict, seed: int, stores: dict,
                           pairs_path, sequences_path, summary_path) -> dict:
    """The workflow's entry: metadata from files, then :func:`build_manifest`.

    ``clean_sidecars``: clean clip id -> its clip sidecar JSON; ``mask_infos``: snow clip id ->
    the masks stage's ``info.json``; ``stores``: ``{"clean": {id: npy}, "masks": {clip: npy}}``
    (recorded in the summary for :meth:`marinesnow.dataset.pairs.PairDataset.from_summary`).
    """
    clean = [clean_meta_from_sidecar(cid, _read_json(p)) for cid, p in clean_sidecars.items()]
    masks, stats = [], {}
    for clip_id, p in mask_infos.items():
        info = _read_json(p)
        masks += mask_metas_from_info(clip_id, info)
        for patch in info["patches"]:
            s = patch["stats"]
            stats[patch["id"]] = {"box": patch["box"], "frames": info["frame_count"], "mode": info["mode"],
                                  "snow_fraction_mean": s["snow_fraction_mean"],
                                  "particles_mean": s["particles_mean"],
                                  "leakage_rms_mean": s["leakage_rms_mean"]}
    spec = DatasetSpec.from_config(dataset_cfg, seed)
    extra = {"stores": stores, "mask_stats": stats, "dataset_config": dataset_cfg}
    return build_manifest(clean, masks, spec, pairs_path, sequences_path, summary_path, extra=extra)


def _read_json(path) -> dict:
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(path, "does not exist") from None
    except json.JSONDecodeError as err:
        raise UserError(path, f"is not valid JSON ({err.msg}, line {err.lineno})") from None
