"""Model configurations as data: a preset is a dict of :class:`ModelConfig` fields."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ..errors import UserError

HEADS = ("image", "gated")


@dataclass(frozen=True)
class ModelConfig:
    """Everything that fixes a BVI-Mamba's architecture (and so the shapes of its weights).

    ``frames``: input frames (odd; the centre one is restored). Front end: ``num_feat``
    channels, ``deformable_groups`` DCN groups, ``extract_blocks`` / ``reconstruct_blocks``
    residual blocks. U-Net: ``embed_dim`` channels after the ``patch_size`` patch embedding,
    one entry of ``depths`` (blocks) and ``heads`` (attention heads) per encoder stage (the
    decoder mirrors all but the deepest); SS2D with ``d_state`` and ``ssm_expand``; feed-
    forwards widened by ``ffn_expansion`` (gated, in the attention block) and ``ffn_mult``.
    ``residual``: the U-Net's output is added to its input (the front end's output, itself the
    centre frame plus a correction), so the full-resolution path reaches the output.
    ``head``: ``image`` (the output is the restored frame, as in the paper) or ``gated`` (a
    predicted snow alpha ``g`` in [0, 1] blends the restoration into the centre input,
    ``out = centre + g · (restored − centre)``: where ``g`` is 0 the input passes through
    untouched, so colour and texture off the snow cannot change; ``alpha_bias`` is the initial
    logit of ``g``, near 0 so the untrained model is close to the identity). ``snow_cues``:
    the alpha also sees two fixed maps of where snow is likely (:mod:`marinesnow.models.cues`:
    the centre frame's white top-hat and its brightness over the neighbours), so that it can
    find the flakes before the network's features have learned to. ``darken_only`` (gated head):
    the gate may only darken, ``out = centre + g · min(restored − centre, 0)``: snow is light
    added to the scene (``M_t`` is bright), so a restoration that is brighter than the input is
    wrong wherever it is, and half of what a restoration gets wrong off the snow (noise, a colour
    bias) cannot reach the output. ``alpha_floor`` (gated head): the gate acts only where the
    model is sure, ``g' = clamp((g − floor) / (1 − floor), 0, 1)``: below the floor the input
    passes through exactly (a gate that leaks a few per cent everywhere, or opens halfway on a
    bright texture, is the harm that remains once the restoration is the identity off the snow).
    ``offset_bound``: when > 0, every alignment DCN's offsets are bounded smoothly to this many
    pixels of its level (``b·tanh(Δ / b)``, BasicVSR++'s bound of 10): an unbounded DCN can
    diverge in training (:mod:`marinesnow.models.diagnostics`); 0 (older files) leaves them free.
    """

    frames: int = 5
    in_ch: int = 3
    num_feat: int = 16
    deformable_groups: int = 8
    extract_blocks: int = 5
    reconstruct_blocks: int = 10
    embed_dim: int = 16
    patch_size: int = 4
    depths: tuple = (8, 8, 8, 8)
    heads: tuple = (8, 8, 8, 8)
    d_state: int = 16
    ssm_expand: int = 2
    ffn_expansion: float = 2.66
    ffn_mult: int = 4
    patch_norm: bool = True
    residual: bool = True
    head: str = "image"  # old model files (without the key) are image-head models
    alpha_bias: float = -4.0
    snow_cues: bool = False  # model files from before the key have none
    darken_only: bool = False  # likewise
    alpha_floor: float = 0.0
    offset_bound: float = 0.0  # model files from before the key: unbounded

    def __post_init__(self):
        object.__setattr__(self, "depths", tuple(int(d) for d in self.depths))
        object.__setattr__(self, "heads", tuple(int(h) for h in self.heads))
        problems = []
        if self.frames < 1 or self.frames % 2 == 0:
            problems.append(f"frames must be odd and >= 1, got {self.frames}")
        if len(self.depths) < 1 or len(self.depths) != len(self.heads):
            problems.append(f"depths {self.depths} and heads {self.heads} need one entry per stage")
        for i, h in enumerate(self.heads):
            if h < 1 or (self.embed_dim * 2 ** i) % h:
                problems.append(f"heads[{i}] = {h} must divide stage {i}'s {self.embed_dim * 2 ** i} channels")
        if self.head not in HEADS:
            problems.append(f"head must be one of {', '.join(HEADS)}, got {self.head!r}")
        if self.snow_cues and self.head != "gated":
            problems.append("snow_cues needs the gated head")
        if self.darken_only and self.head != "gated":
            problems.append("darken_only needs the gated head")
        if not 0.0 <= self.alpha_floor < 1.0:
            problems.append(f"alpha_floor must be in [0, 1), got {self.alpha_floor}")
        elif self.alpha_floor and self.head != "gated":
            problems.append("alpha_floor needs the gated head")
        if not self.offset_bound >= 0.0:
            problems.append(f"offset_bound must be >= 0 (0: unbounded), got {self.offset_bound}")
        if self.num_feat % self.deformable_groups:
            problems.append(f"deformable_groups {self.deformable_groups} must divide num_feat {self.num_feat}")
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def multiple(self) -> int:
        """Inputs are padded (inside the model) to a multiple of this."""
        m = self.patch_size * 2 ** (len(self.depths) - 1)
        return m if m % 4 == 0 else m * 4

    def to_dict(self) -> dict:
        d = asdict(self)
        d["depths"], d["heads"] = list(self.depths), list(self.heads)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown model config keys {sorted(unknown)}")
        return cls(**d)


#: the gated head's own options, as a model without a gate has them
GATE_DEFAULTS = {"snow_cues": False, "darken_only": False, "alpha_floor": 0.0}

#: The paper's configuration (BVI-Mamba's public config) and a small one for the CPU demo, both
#: with the gated head (do no harm by construction; ``model: {head: image}`` gives the paper's).
#: The recipe's candidate (config/pretrain.yaml) adds the snow cues, a darken-only gate and an
#: alpha floor of 0.5 to the tiny one; it is not shipped (it broke SfM on the demo's eval_light).
PRESETS: dict[str, dict] = {
    "paper": dict(frames=5, num_feat=16, deformable_groups=8, extract_blocks=5, reconstruct_blocks=10,
                  embed_dim=16, patch_size=4, depths=[8, 8, 8, 8], heads=[8, 8, 8, 8], d_state=16, ssm_expand=2, head="gated"),
    "tiny": dict(frames=5, num_feat=8, deformable_groups=2, extract_blocks=1, reconstruct_blocks=2,
                 embed_dim=16, patch_size=4, depths=[1, 1, 1, 1], heads=[2, 2, 2, 2], d_state=16, ssm_expand=2,
                 ffn_mult=2, head="gated"),
}


def model_config(preset: str = "paper", overrides: dict | None = None, where: str = "train.preset") -> ModelConfig:
    """The :class:`ModelConfig` of ``preset`` with ``overrides`` applied (a :class:`UserError` if bad)."""
    if preset not in PRESETS:
        raise UserError(where, f"unknown model preset {preset!r}; choose one of {sorted(PRESETS)}")
    merged = {**PRESETS[preset], **(overrides or {})}
    if merged.get("head") == "image":  # the gate's options belong to the gate: {head: image} drops the preset's
        merged.update({k: GATE_DEFAULTS[k] for k in GATE_DEFAULTS if k not in (overrides or {})})
    try:
        return ModelConfig.from_dict(merged)
    except (TypeError, ValueError) as err:
        raise UserError(where, f"bad model config: {err}") from None
