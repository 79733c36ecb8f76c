"""`AssistantDesign`: everything the exported assistant is made of, as plain values: the vehicle
spec the baseline, the mask and the normalization read, the adapter's settings, the ECBF design and
the actor's layers (float32 weights). The C, the modelDescription and the GUID are functions of it."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from ecoassist.safety.design import EcbfDesign
from ecoassist.vehicle.spec import VehicleSpec
from ecoassist.world.adapter import PolicyAdapter


@dataclass(frozen=True)
class Layer:
    weight: np.ndarray  # (out, in) float32, as torch's Linear holds it
    bias: np.ndarray  # (out,) float32


@dataclass(frozen=True)
class AssistantDesign:
    spec: VehicleSpec
    mode: str  # "plain" or "residual" (ecoassist/world/adapter.py)
    agent_period: int
    radar_range_m: float
    residual_scale: float
    dwell_steps: tuple[int, int, int]  # the residual gear options' dwells (short, own, long), plant steps
    step_s: float
    ecbf: EcbfDesign
    torso: tuple[Layer, ...]  # Linear -> ELU each
    head: Layer  # [mean (1) | std (1) | logits (3)]
    policy_sha256: str = ""

    @classmethod
    def of(cls, adapter: PolicyAdapter, actor, ecbf: EcbfDesign, step_s: float,
           policy_sha256: str = "") -> AssistantDesign:
        """From the policy's adapter, its actor network (ecoassist.agents.mpo.networks.Actor), the filter's
        design and the plant step the adapter was made for."""
        import torch

        linears = [m for m in actor.torso if isinstance(m, torch.nn.Linear)]
        elus = [m for m in actor.torso if isinstance(m, torch.nn.ELU)]
        if len(elus) != len(linears) or any(e.alpha != 1.0 for e in elus):
            raise ValueError("the actor's torso is not Linear -> ELU(alpha=1) layers; the exporter knows no other")
        if actor.cont_dim != 1 or tuple(actor.disc_sizes) != (3,):
            raise ValueError(f"the actor has {actor.cont_dim} continuous and {actor.disc_sizes} discrete outputs; "
                             "the assistant's action is one torque and one gear option of three")

        def layer(m) -> Layer:
            return Layer(m.weight.detach().cpu().numpy().astype(np.float32),
                         m.bias.detach().cpu().numpy().astype(np.float32))

        return cls(spec=adapter.spec, mode=adapter.mode, agent_period=adapter.agent_period,
                   radar_range_m=float(adapter.radar_range), residual_scale=float(adapter.residual_scale),
                   dwell_steps=tuple(int(d) for d in adapter.dwell_steps), step_s=float(step_s),
                   ecbf=ecbf, torso=tuple(layer(m) for m in linears), head=layer(actor.head),
                   policy_sha256=policy_sha256)

    @property
    def n_obs(self) -> int:
        return int(self.torso[0].weight.shape[1])

    def digest(self) -> str:
        """sha256 over every value the C is made of (names the GUID)."""
        h = hashlib.sha256()
        meta = {"spec": repr(self.spec), "mode": self.mode, "agent_period": self.agent_period,
                "radar_range_m": self.radar_range_m, "residual_scale": self.residual_scale,
                "dwell_steps": self.dwell_steps, "step_s": self.step_s, "ecbf": repr(self.ecbf)}
        h.update(json.dumps(meta, sort_keys=True).encode())
        for layer in (*self.torso, self.head):
            h.update(layer.weight.tobytes())
            h.update(layer.bias.tobytes())
        return h.hexdigest()

