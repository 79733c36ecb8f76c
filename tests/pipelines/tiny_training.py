"""A training run small enough for a test: a 40 s cycle of its own, an agent acting every 1 s (40 steps
an episode), 16x16 networks, a few warm-start and critic steps, one validation episode; a run of
160 agent steps takes a few seconds."""

from __future__ import annotations

import math
from pathlib import Path

AGENT = "{hidden_sizes: [16, 16], batch_size: 24, num_samples: 4, learning_starts: 20, retrace_steps: 3}"


def tiny_config(tmp_path: Path, total_steps: int = 160, checkpoint_every: int = 40, mode: str = "residual",
                agent: str = AGENT, extra: str = "") -> Path:
    cycle = tmp_path / "hump.csv"
    if not cycle.exists():
        cycle.write_text("time_s,speed_kmh\n" + "".join(f"{t},{30 * math.sin(math.pi * t / 40):.3f}\n"
                                                         for t in range(41)))
    path = tmp_path / f"tiny_{mode}.yaml"
    path.write_text(f"""name: tiny
agent: {agent}
training:
  cycle: {cycle}
  total_steps: {total_steps}
  agent_period: 10
  checkpoint_every: {checkpoint_every}
  validate_every: 1
  validation: {{masses_kg: [7500]}}
  policy: {{mode: {mode}, baseline_dwell_s: 2.0, residual_scale: 0.2}}
  warm_start: {{enabled: true, clone_steps: 30, critic_steps: 20, clone_epochs: 2}}
campaign:
  cycles: [{cycle}]
  drivers: [{{name: conscientious, initial_gap_m: 20}}]
  controllers: [rl_ecbf]
  seeds: [0]
  workers: 1
{extra}""")
    return path
