"""MPO hyperparameters, validated when built: an unknown key or an out-of-range value raises a
pydantic `ValidationError` whose message names the field.

`MPOConfig.paper()` is the paper's Table 1: actor and critic lr 1e-5, E-step bound ε = 0.1 (the
"dual constraint"), ε_μ = 0.1, ε_σ = 0.001, ε_d = 0.1, α_c = α_d = 10 initially, γ = 0.99, Retrace
over 15 steps, 3×256 MLPs. The paper leaves the rest unstated; ours: batch 256 states, 20 action
samples per state, η = 10 initially, target networks copied every 100 learner steps (acme's default).

`MPOConfig()`, the training default, differs from the paper only in the learning rates: 3e-4 for
actor and critic instead of 1e-5. Evidence (tests/benchmarks/test_bench_mpo.py, one CPU thread): with
1e-5 Pendulum-v1 scores -1767 after 6000 env steps (-1396 after 4000 and -1684 after 8000 in a
separate run: no progress), while with 3e-4 it passes -300 within
6000-8000 steps and scores -114 after 12 000; CartPole-v1 reaches 500 by 10 000-20 000 steps and
the hybrid toy env -1.33 after 10 000 (oracle -0.85, random -21). The paper trains far longer than
a CPU budget allows.

`batch_size` counts states: each update samples batch_size // (retrace_steps + 1) sequences
(16 by default) of retrace_steps transitions, i.e. retrace_steps + 1 states each; the E-step,
M-step and V(s) of the Retrace targets all use the same states and action samples.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

PAPER_LR = 1e-5


class MPOConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    # Optimisation
    actor_lr: float = Field(3e-4, gt=0, lt=1, description="Adam lr of the policy (paper: 1e-5)")
    critic_lr: float = Field(3e-4, gt=0, lt=1, description="Adam lr of the Q-function (paper: 1e-5)")
    dual_lr: float = Field(1e-2, gt=0, lt=10, description="Adam lr of η and the α's (in softplus space)")
    max_grad_norm: float | None = Field(40.0, gt=0, description="gradient-norm clip per network; None: off")

    # E-step (non-parametric policy q)
    epsilon: float = Field(0.1, gt=0, description="E-step bound on KL(q || π) (the paper's 'dual constraint')")
    init_temperature: float = Field(10.0, gt=0, description="initial η")
    temperature_solve: Literal["gradient", "exact"] = Field(
        "gradient", description="'gradient': Adam on the dual; 'exact': bisection on η per batch so KL(q||π) = ε"
    )
    num_samples: int = Field(20, ge=1, le=4096, description="continuous action samples per state")
    discrete_e_step: Literal["enumerate", "sample"] = Field(
        "enumerate",
        description="'enumerate': each continuous sample is paired with every discrete joint option; "
        "'sample': num_samples joint samples from the factorised policy",
    )

    # M-step (parametric policy π, decoupled KL constraints)
    epsilon_mean: float = Field(0.1, gt=0, description="ε_μ: bound on KL of the Gaussian mean")
    epsilon_stddev: float = Field(1e-3, gt=0, description="ε_σ: bound on KL of the Gaussian covariance")
    epsilon_discrete: float = Field(0.1, gt=0, description="ε_d: bound on KL of each categorical part")
    init_alpha_continuous: float = Field(10.0, gt=0, description="α_c: initial α_μ and α_σ")
    init_alpha_stddev: float | None = Field(None, gt=0, description="initial α_σ; None: init_alpha_continuous "
                                            "(acme starts it at 1000 so the std barely moves)")
    init_alpha_discrete: float = Field(10.0, gt=0, description="α_d: initial multiplier of each categorical KL")
    per_dim_kl: bool = Field(True, description="constrain the Gaussian KLs per action dimension")
    init_std: float = Field(0.5, gt=0, description="initial std of the Gaussian over the pre-tanh action")
    min_std: float = Field(1e-4, gt=0, description="floor on the policy std")

    # Critic (Retrace)
    gamma: float = Field(0.99, gt=0, le=1, description="discount")
    retrace_steps: int = Field(15, ge=1, le=1000, description="sequence length T of the Retrace targets")
    retrace_lambda: float = Field(1.0, ge=0, le=1, description="λ in c = λ min(1, π/μ)")

    # Networks
    hidden_sizes: tuple[int, ...] = Field((256, 256, 256), min_length=1, description="MLP widths, actor and critic")
    target_update_period: int = Field(100, ge=1, description="learner steps between hard target-network copies")

    # Replay and schedule
    batch_size: int = Field(256, ge=2, description="states per learner update (sequences × (retrace_steps + 1))")
    replay_capacity: int = Field(1_000_000, ge=1, description="environment steps kept")
    learning_starts: int = Field(1000, ge=0, description="environment steps before the first update")
    updates_per_step: float = Field(1.0, gt=0, le=64, description="learner updates per environment step")
    bc_weight: float = Field(0.0, ge=0, description="weight of the behaviour regulariser on the demonstrations "
                             "of each batch (TD3+BC-style; 0: off)")
    bc_decay: float = Field(1.0, gt=0, le=1, description="factor on bc_weight per learner step")
    demo_ratio: float = Field(0.0, ge=0, le=1, description="share of each batch's sequences drawn from the "
                              "demonstrations (agent.demos), while it holds any")

    # Misc
    compile: bool = Field(False, description="torch.compile the learner's loss (forward and backward): "
                          "several times fewer operator dispatches per update; the first update compiles it")
    seed: int = Field(0, ge=0, description="seeds torch, numpy and the env's first reset")
    device: str = Field("auto", description="'auto' (CUDA if available, else CPU), 'cpu', 'cuda' or 'cuda:N'")

    @field_validator("hidden_sizes")
    @classmethod
    def _positive_widths(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(w < 1 for w in v):
            raise ValueError("every width must be >= 1")
        return v

    @field_validator("device")
    @classmethod
    def _known_device(cls, v: str) -> str:
        if v not in ("auto", "cpu", "cuda") and not (v.startswith("cuda:") and v[5:].isdigit()):
            raise ValueError("must be 'auto', 'cpu', 'cuda' or 'cuda:N'")
        return v

    @model_validator(mode="after")
    def _batch_holds_a_sequence(self) -> MPOConfig:
        if self.batch_size < self.retrace_steps + 1:
            raise ValueError(
                f"batch_size ({self.batch_size}) must hold at least one sequence of retrace_steps + 1 "
                f"= {self.retrace_steps + 1} states"
            )
        if self.replay_capacity < self.retrace_steps:
            raise ValueError(f"replay_capacity must be >= retrace_steps ({self.retrace_steps})")
        return self

    @property
    def num_sequences(self) -> int:
        """Sequences per batch: each brings retrace_steps transitions and retrace_steps + 1 states."""
        return self.batch_size // (self.retrace_steps + 1)

    @classmethod
    def paper(cls, **overrides: Any) -> MPOConfig:
        """The paper's Table 1 (learning rates 1e-5); other fields at their defaults unless overridden."""
        return cls(**{"actor_lr": PAPER_LR, "critic_lr": PAPER_LR, **overrides})

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for checkpoints loadable with weights_only=True)."""
        d = self.model_dump()
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d
