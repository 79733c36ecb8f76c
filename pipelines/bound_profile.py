"""Where Tier B's time goes on one window, and what each lever buys: the same relaxed and fixed-gear
solves with the NLP built in different ways (`Build`) and solved with different strategies, side by
side in one run on the same window.

    python -m ecoassist.pipelines.bound_profile --end-s 15 [--variants expand map map-jit ...]

Prints one line per variant (`--readme`: also into the README between its markers): build (and
compile) time, the relaxed solve's wall time, IPOPT iterations, the time in IPOPT's function
evaluations (f, g, ∇f, Jacobian, Hessian) and the rest (IPOPT's own linear algebra), the reward
reached, and the fixed-gear solve (warm, from the reference on the model).
"""

from __future__ import annotations

import argparse
import os
import time

from ecoassist.bound.ocp import EPS_ABS, IPOPT_TIMES, Build, as_guess

LIB = "runs/bound_cache/nlp_lib"  # the compiled NLPs, shared with `ecoassist bound --tier B`
# name -> (how the NLP is built, IPOPT options, the ε steps of the relaxed solve from the reference)
VARIANTS: dict[str, tuple[Build, dict, tuple[float, ...] | None]] = {
    "expand": (Build(expand=True, jit=False), {}, None),  # the first version
    "stage-hessian": (Build(expand=True, stage_hessian=True, library_dir=LIB), {}, None),  # the default
    "map": (Build(expand=False, jit=False), {}, None),
    "map-jit": (Build(expand=False, jit=True, library_dir=LIB), {}, None),
    "map-jit-O2": (Build(expand=False, jit=True, jit_flags=("-O2",), library_dir=LIB), {}, None),
    "expand-jit": (Build(expand=True, jit=True, library_dir=LIB), {}, None),
    "map-jit-1eps": (Build(expand=False, jit=True, library_dir=LIB), {}, (EPS_ABS,)),
    "map-jit-2eps": (Build(expand=False, jit=True, library_dir=LIB), {}, (0.1, EPS_ABS)),
    "map-jit-lbfgs": (Build(expand=False, jit=True, library_dir=LIB),
                      {"ipopt.hessian_approximation": "limited-memory"}, None),
}


def profile(end_s: float, names: list[str], say=print) -> list[str]:
    from ecoassist.bound import ocp as ocp_module
    from ecoassist.bound.dp import DpSettings
    from ecoassist.pipelines.bound_episode import build_problem, reference_on_model, tier_b_ocp
    from ecoassist.pipelines.cli import DEFAULT_CONFIG
    from ecoassist.pipelines.config import load_experiment

    cfg = load_experiment(DEFAULT_CONFIG)
    p = build_problem(cfg, "artemis_urban", "conscientious", 7500.0, DpSettings(), end_s=end_s)
    lines = [f"window: the first {end_s:g} s of artemis_urban, conscientious, 7.5 t (load average "
             f"{os.getloadavg()[0]:.1f} at the start); times are wall seconds",
             f"{'variant':<16} {'build':>7} {'relaxed':>8} {'iter':>5} {'f+g':>6} {'grad':>6} {'jac':>6} {'hess':>6} "
          f"{'ipopt':>6} {'reward':>8} {'status':<18} {'fixed':>7} {'iter':>5}"]
    for line in lines:
        say(line)
    for name in names:
        build, ipopt, steps = VARIANTS[name]
        saved = ocp_module.EPS_CONTINUATION
        if steps is not None:
            ocp_module.EPS_CONTINUATION = steps
        try:
            ocp = tier_b_ocp(p, ipopt, build)
            ref, gears = reference_on_model(p, ocp)
            t0 = time.perf_counter()
            sol = ocp.solve(as_guess(ref))
            wall = time.perf_counter() - t0
            tm = dict(ocp.times)
            fixed = ocp.solve(as_guess(ref), gears, warm=True)
        finally:
            ocp_module.EPS_CONTINUATION = saved
        t = [tm.get(k, 0.0) for k in IPOPT_TIMES]
        lines.append(f"{name:<16} {ocp.build_s:>6.1f}s {wall:>7.1f}s {sol.iterations:>5d} {t[0] + t[1]:>5.1f}s "
                     f"{t[2]:>5.1f}s {t[3]:>5.1f}s {t[4]:>5.1f}s {wall - sum(t):>5.1f}s {sol.reward_mean:>8.4f} "
                     f"{sol.status:<18} {fixed.wall_s:>6.1f}s {fixed.iterations:>5d}")
        say(lines[-1])
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--end-s", type=float, default=15.0)
    ap.add_argument("--variants", nargs="+", default=["expand", "map", "map-jit"], choices=sorted(VARIANTS))
    ap.add_argument("--readme", help="write the table between the '<!-- bound-tier-b-profile:begin -->' and "
                    "'<!-- bound-tier-b-profile:end -->' markers of this file")
    args = ap.parse_args(argv)
    lines = profile(args.end_s, args.variants, lambda line: print(line, flush=True))
    if args.readme:
        from pathlib import Path

        from ecoassist.io import write_text_atomic
        from ecoassist.pipelines.results import replace_between

        readme = Path(args.readme)
        command = (f"python -m ecoassist.pipelines.bound_profile --end-s {args.end_s:g} --variants "
                   f"{' '.join(args.variants)} --readme {readme.name}")
        body = f"`{command}` wrote:\n\n```text\n" + "\n".join(lines) + "\n```\n"
        write_text_atomic(readme, replace_between(readme.read_text(), "bound-tier-b-profile", body, readme))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
