"""Reading checkpoints and policy files without trusting them: `torch.load(weights_only=True)` only
(tensors and plain containers: a pickled object is refused, never run), our format, and, where the
caller says which env the agent is for, its observation and action spaces and its config. Every
refusal is one `CheckpointError` naming the file and the problem."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from ecoassist.agents.mpo.spaces import ActionLayout, space_from_dict
from ecoassist.errors import CheckpointError

CHECKPOINT_FORMAT = "ecoassist.mpo/1"
REQUIRED = ("config", "observation_space", "action_space", "networks", "optimizers", "counters", "rng")
ZIP_MAGIC, PICKLE_PROTOCOL = b"PK\x03\x04", b"\x80"  # torch.save's archive; its legacy format, a pickle
RUNTIME_ONLY = ("device", "compile")  # config fields that change how an update runs, not what it computes


class SpaceMismatch(CheckpointError):
    """A checkpoint made for another observation or action space (`part`)."""

    def __init__(self, path: Path, part: str, expected: spaces.Space, found: spaces.Space) -> None:
        self.path, self.part, self.expected, self.found = path, part, expected, found
        super().__init__(f"{path}: made for another {part} space: expected {expected}, found {found}")


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The state dict of an MPO checkpoint file, refused unless it is one (see the module docstring)."""
    return read_format(Path(path), CHECKPOINT_FORMAT, "MPO checkpoint", REQUIRED)


def read_format(path: Path, fmt: str, what: str, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """A file of one of our formats (`fmt`, named `what` in messages) read through `read_weights_only`,
    refused unless it is one and has the `required` keys."""
    state = read_weights_only(path)
    found = state.get("format") if isinstance(state, dict) else type(state).__name__
    if found != fmt:
        raise CheckpointError(f"{path}: not an EcoAssist {what} (format {found!r}, expected {fmt!r})")
    missing = [k for k in required if k not in state]
    if missing:
        raise CheckpointError(f"{path}: incomplete checkpoint (no {', '.join(missing)})")
    return state


def read_weights_only(path: Path) -> Any:
    """What a torch file holds, read with `weights_only` (tensors and plain containers); a missing,
    empty, foreign, damaged or pickled file is one CheckpointError naming it. Any format of ours reads
    through here (MPO checkpoints, the SB3 actor files)."""
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found" if not path.exists() else f"{path}: not a file")
    try:
        with path.open("rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not magic:
        raise CheckpointError(f"{path}: empty file, not a checkpoint")
    if not magic.startswith((ZIP_MAGIC, PICKLE_PROTOCOL)):
        raise CheckpointError(f"{path}: not a torch file (a checkpoint is a torch.save zip archive)")
    try:
        with warnings.catch_warnings():  # torch's remarks on a file about to be refused are noise
            warnings.simplefilter("ignore")
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" in str(exc):
            raise CheckpointError(f"{path}: refused: it holds pickled Python objects, not only tensors "
                                  "(never loaded; a checkpoint is read with weights_only)") from None
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt)") from None
    except Exception as exc:  # torch's reader raises anything from EOFError to OSError on a damaged archive
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated, or not a torch file: "
                              f"{type(exc).__name__})") from None
    return state


def _space(path: Path, state: dict[str, Any], key: str) -> spaces.Space:
    try:
        return space_from_dict(state[key])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: malformed checkpoint ({key}: {type(exc).__name__})") from None


def check_spaces(path: Path, state: dict[str, Any], observation_space: spaces.Space | None = None,
                 action_space: spaces.Space | None = None) -> None:
    """Refuse a checkpoint whose networks do not fit these spaces: another observation shape, or another
    action layout (continuous size and bounds, discrete sizes). Tuple vs Dict of the same parts fits."""
    if observation_space is not None:
        found = _space(path, state, "observation_space")
        if tuple(found.shape or ()) != tuple(observation_space.shape or ()):
            raise SpaceMismatch(path, "observation", observation_space, found)
    if action_space is not None:
        found = _space(path, state, "action_space")
        try:
            a, b = ActionLayout.from_space(action_space), ActionLayout.from_space(found)
        except ValueError:
            raise SpaceMismatch(path, "action", action_space, found) from None
        same = (a.cont_dim, a.disc_sizes, a.disc_starts) == (b.cont_dim, b.disc_sizes, b.disc_starts) and \
            np.allclose(a.low, b.low) and np.allclose(a.high, b.high)
        if not same:
            raise SpaceMismatch(path, "action", action_space, found)


def check_config(path: Path, state: dict[str, Any], config: dict[str, Any]) -> None:
    """Refuse a checkpoint made with another agent config (`config`: MPOConfig.to_dict())."""
    found = state["config"] if isinstance(state["config"], dict) else {}
    diff = [k for k in sorted(set(config) | set(found)) if k not in RUNTIME_ONLY and found.get(k) != config.get(k)]
    if diff:
        k = diff[0]
        more = f" (and {len(diff) - 1} more)" if len(diff) > 1 else ""
        raise CheckpointError(f"{path}: made with another agent config: {k} is {found.get(k)!r} in the checkpoint, "
                              f"{config.get(k)!r} in the config{more}")
