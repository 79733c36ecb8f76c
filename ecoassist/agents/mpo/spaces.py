"""The env's action space seen as the agent's parts: at most one continuous vector (a Box, flattened,
normalised to [-1, 1]^D) and K discrete choices (Discrete parts, in order). Also converts spaces to
plain dicts and back, so checkpoints need no pickled objects."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces


@dataclass(frozen=True)
class ActionLayout:
    kind: str  # "box" | "discrete" | "tuple" | "dict"
    cont_dim: int
    low: np.ndarray  # (D,) float64, Box bounds
    high: np.ndarray
    box_shape: tuple[int, ...]
    box_dtype: np.dtype
    disc_sizes: tuple[int, ...]
    disc_starts: tuple[int, ...]
    keys: tuple[Any, ...]  # Tuple positions or Dict keys in the space's order ((), for box/discrete)
    box_key: Any  # which key holds the Box (None if none)

    @classmethod
    def from_space(cls, space: spaces.Space) -> ActionLayout:
        if isinstance(space, spaces.Box | spaces.Discrete):
            parts: list[tuple[Any, spaces.Space]] = [(None, space)]
            kind = "box" if isinstance(space, spaces.Box) else "discrete"
        elif isinstance(space, spaces.Tuple):
            parts, kind = list(enumerate(space.spaces)), "tuple"
        elif isinstance(space, spaces.Dict):
            parts, kind = list(space.spaces.items()), "dict"
        else:
            raise ValueError(f"unsupported action space {space!r}: use Box, Discrete, or a Tuple/Dict of those")
        boxes = [(k, s) for k, s in parts if isinstance(s, spaces.Box)]
        discs = [(k, s) for k, s in parts if isinstance(s, spaces.Discrete)]
        if len(boxes) + len(discs) != len(parts) or len(boxes) > 1 or not parts:
            raise ValueError(f"unsupported action space {space!r}: at most one Box and any number of Discrete parts")
        if boxes:
            box = boxes[0][1]
            if not np.issubdtype(box.dtype, np.floating):
                raise ValueError(f"action Box must have a float dtype, got {box.dtype}")
            if not (np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))):
                raise ValueError("action Box must have finite bounds (the policy is scaled onto them)")
            low, high = box.low.astype(np.float64).ravel(), box.high.astype(np.float64).ravel()
            shape, dtype, box_key = box.shape, box.dtype, boxes[0][0]
        else:
            low = high = np.zeros(0)
            shape, dtype, box_key = (0,), np.dtype(np.float32), None
        return cls(
            kind=kind,
            cont_dim=int(low.size),
            low=low,
            high=high,
            box_shape=tuple(shape),
            box_dtype=np.dtype(dtype),
            disc_sizes=tuple(int(s.n) for _, s in discs),
            disc_starts=tuple(int(s.start) for _, s in discs),
            keys=tuple(k for k, _ in parts) if kind in ("tuple", "dict") else (),
            box_key=box_key,
        )

    @property
    def mask_dim(self) -> int:
        return sum(self.disc_sizes)

    def to_env(self, cont: np.ndarray, disc: np.ndarray) -> Any:
        """cont: (D,) in [-1, 1] (tanh-squashed); disc: (K,) option indices -> the env's action format."""
        box = None
        if self.cont_dim:
            box = (self.low + (cont.astype(np.float64) + 1.0) * 0.5 * (self.high - self.low)).reshape(self.box_shape)
            box = np.clip(box, self.low.reshape(self.box_shape), self.high.reshape(self.box_shape))
            box = box.astype(self.box_dtype)
        ints = [int(d) + s for d, s in zip(disc, self.disc_starts, strict=True)]
        if self.kind == "box":
            return box
        if self.kind == "discrete":
            return ints[0]
        values, it = [], iter(ints)
        for k in self.keys:
            values.append(box if k == self.box_key else next(it))
        return tuple(values) if self.kind == "tuple" else dict(zip(self.keys, values, strict=True))

    def normalize_mask(self, mask: Any) -> np.ndarray | None:
        """An env's action mask -> flat bool (sum n_k,) or None (all allowed). Accepts a flat array over
        all Discrete parts in order, a sequence of one array per part, or (Dict spaces) a dict by key."""
        if mask is None or not self.disc_sizes:
            return None
        if isinstance(mask, dict):
            mask = [mask[k] for k in self.keys if k != self.box_key]
        elif isinstance(mask, list | tuple) and len(self.disc_sizes) > 1 and len(mask) == len(self.disc_sizes):
            mask = list(mask)
        if isinstance(mask, list) and mask and np.ndim(mask[0]) == 1:
            flat = np.concatenate([np.asarray(m, dtype=bool).ravel() for m in mask])
        else:
            flat = np.asarray(mask, dtype=bool).ravel()
        if flat.size != self.mask_dim:
            raise ValueError(f"action mask has {flat.size} entries, expected {self.mask_dim} (sizes {self.disc_sizes})")
        for k, part in enumerate(np.split(flat, np.cumsum(self.disc_sizes)[:-1])):
            if not part.any():
                raise ValueError(f"action mask forbids every option of discrete part {k}")
        return flat


def space_to_dict(space: spaces.Space) -> dict[str, Any]:
    """A Box/Discrete/Tuple/Dict space as primitives (lists, floats, strings)."""
    if isinstance(space, spaces.Box):
        return {"type": "Box", "low": space.low.tolist(), "high": space.high.tolist(), "shape": list(space.shape),
                "dtype": str(space.dtype)}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Tuple):
        return {"type": "Tuple", "spaces": [space_to_dict(s) for s in space.spaces]}
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "keys": list(space.spaces), "spaces": [space_to_dict(s) for s in space.spaces.values()]}
    raise ValueError(f"cannot serialise space {space!r}")


def space_from_dict(d: dict[str, Any]) -> spaces.Space:
    t = d["type"]
    if t == "Box":
        dtype = np.dtype(d["dtype"])
        return spaces.Box(np.array(d["low"], dtype=dtype), np.array(d["high"], dtype=dtype),
                          shape=tuple(d["shape"]), dtype=dtype)
    if t == "Discrete":
        return spaces.Discrete(d["n"], start=d["start"])
    if t == "Tuple":
        return spaces.Tuple([space_from_dict(s) for s in d["spaces"]])
    if t == "Dict":
        return spaces.Dict({k: space_from_dict(s) for k, s in zip(d["keys"], d["spaces"], strict=True)})
    raise ValueError(f"unknown space type {t!r}")
