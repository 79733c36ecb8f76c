"""The trained actor as an ONNX graph, for a deployment team's inference stack.

`export_actor_onnx(policy file, out.onnx)` writes the deterministic actor of an MPO policy file (or
checkpoint): input `observation`, the adapter's normalized observation (float32, [batch, n], batch
dynamic; `ecoassist/world/adapter.py`); outputs `torque_action`, the deterministic u in [-1, 1] that
`MPOPolicy.act(..., deterministic=True)` gives (the Gaussian's mean, tanh-squashed onto the action
Box and clipped), and `gear_logits`, the gear options' unmasked logits: the caller masks the options
the adapter forbids and takes the argmax, as `act` does. The graph's metadata_props name the
observations, the policy mode, the policy file's sha256 and these conventions, so the file explains
itself without our code.

Exported with torch's TorchScript-based exporter (`dynamo=False`): the torch.export-based default of
torch >= 2.9 needs onnxscript, which this project does not depend on; the actor is a plain MLP, which
that exporter covers fully at opset 17.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from pathlib import Path

import onnx
import torch
from torch import nn

from ecoassist.agents.mpo.agent import MPOAgent
from ecoassist.agents.mpo.checkpoint import check_spaces, read_checkpoint
from ecoassist.agents.mpo.networks import Actor
from ecoassist.agents.mpo.spaces import ActionLayout
from ecoassist.errors import CheckpointError
from ecoassist.io import check_writable, write_bytes_atomic
from ecoassist.world.adapter import action_space, observation_names

FORMAT = "ecoassist.actor-onnx/1"
OPSET = 17
INPUT, TORQUE, GEAR_LOGITS = "observation", "torque_action", "gear_logits"
GEAR_OPTIONS = {"plain": ("downshift", "hold", "upshift"),
                "residual": ("short dwell", "the baseline's dwell", "long dwell")}  # fmt: skip


class DeterministicActor(nn.Module):
    """The actor's deterministic action as one graph: observation -> (squashed u, gear logits)."""

    def __init__(self, actor: Actor, layout: ActionLayout) -> None:
        super().__init__()
        self.actor = actor
        self.register_buffer("low", torch.as_tensor(layout.low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(layout.high, dtype=torch.float32))

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p = self.actor(observation)  # no mask: the logits go out raw, the caller applies its mask
        box = self.low + (torch.tanh(p.mean) + 1.0) * 0.5 * (self.high - self.low)  # ActionLayout.to_env
        return torch.clamp(box, self.low, self.high), p.logits


def policy_mode(path: Path, n_observations: int) -> str:
    """The adapter mode whose observation a policy of `n_observations` inputs reads."""
    for mode in ("plain", "residual"):
        if len(observation_names(mode)) == n_observations:
            return mode
    raise CheckpointError(f"{path}: a policy of {n_observations} observations, neither the plain mode's "
                          f"({len(observation_names('plain'))}) nor the residual mode's "
                          f"({len(observation_names('residual'))})")  # fmt: skip


def export_actor_onnx(policy: Path, path: Path, *, opset: int = OPSET) -> Path:
    """Write `policy`'s (an MPO policy file or checkpoint) deterministic actor to `path` as ONNX (module
    docstring); returns `path`. A file that is not an EcoAssist policy is one CheckpointError naming it."""
    policy, path = Path(policy), Path(path)
    check_writable(path)
    state = read_checkpoint(policy)
    check_spaces(policy, state, action_space=action_space())  # u and a gear option of three, either mode
    # only the actor is needed: no compiled update (compile is a runtime-only field, checkpoint.RUNTIME_ONLY)
    state = {**state, "config": {**state["config"], "compile": False}}
    agent = MPOAgent.from_checkpoint(state, policy, device="cpu")
    n_obs = int(agent.policy.observation_space.shape[0])
    mode = policy_mode(policy, n_obs)
    module = DeterministicActor(agent.policy.network, agent.policy.layout).eval()
    buffer = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch deprecates the exporter chosen above, on purpose
        torch.onnx.export(
            module, (torch.zeros(1, n_obs),), buffer, dynamo=False, opset_version=opset,
            input_names=[INPUT], output_names=[TORQUE, GEAR_LOGITS],
            dynamic_axes={INPUT: {0: "batch"}, TORQUE: {0: "batch"}, GEAR_LOGITS: {0: "batch"}},
        )  # fmt: skip
    model = onnx.load_from_string(buffer.getvalue())
    names = observation_names(mode)
    model.producer_name, model.doc_string = "ecoassist", f"EcoAssist MPO actor of {policy.name} ({mode} mode)"
    model.graph.input[0].doc_string = "normalized observation (ecoassist.observation_names, in that order)"
    model.graph.output[0].doc_string = "deterministic u in [-1, 1]: tanh of the Gaussian mean, clipped"
    model.graph.output[1].doc_string = "gear option logits, unmasked: mask the forbidden options, take the argmax"
    meta = {
        "ecoassist.format": FORMAT,
        "ecoassist.mode": mode,
        "ecoassist.observation_names": json.dumps(list(names)),
        "ecoassist.gear_options": json.dumps(list(GEAR_OPTIONS[mode])),
        "ecoassist.policy_file": policy.name,
        "ecoassist.policy_sha256": hashlib.sha256(policy.read_bytes()).hexdigest(),
    }
    onnx.helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    return write_bytes_atomic(path, model.SerializeToString())


def actor_metadata(path: Path) -> dict[str, str]:
    """The metadata_props of an exported actor (what export_actor_onnx wrote)."""
    return {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
