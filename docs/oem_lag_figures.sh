#!/bin/sh
# Issue 16 on oem_demo: identify the FMU (torque lag, margin), then baseline_ecbf on
# pipelines/configs/oem_lag.yaml before (the spec without its lag, the former margin: 99.5 % of
# |a - a_nominal| of a lag-free model) and after (the identified spec: its lag, the new margin).
# Prints the figures of the README's OEM section. Run from the repository root.
set -e
E=${ECOASSIST:-.venv/bin/ecoassist}
PY=${PYTHON:-.venv/bin/python}
mkdir -p runs/oem_lag
$E identify --fmu fmu/build/oem_demo.fmu --map models/signal_maps/oem_demo.yaml -o runs/oem_lag/oem_demo_spec.yaml \
  --mass-range 5000 10000 --against oem_demo > runs/oem_lag/identify.txt
# before: the spec as identification gave it until now (no lag) with the former margin
$PY - <<'PY'
import json, yaml
spec = yaml.safe_load(open("runs/oem_lag/oem_demo_spec.yaml"))
spec.pop("torque_lag")
spec["acceleration_residual_mps2"] = json.load(open("runs/oem_lag/oem_demo_spec.fit.json"))[
    "robust_margin_former_estimate_mps2"]
yaml.safe_dump(spec, open("runs/oem_lag/before_spec.yaml", "w"), sort_keys=False)
PY
sed "s|^name: oem_lag|name: oem_lag_before|; s|^  vehicle: .*|  vehicle: runs/oem_lag/before_spec.yaml|; \
  s|^extends: safety.yaml|extends: $(pwd)/pipelines/configs/safety.yaml|" pipelines/configs/oem_lag.yaml \
  > runs/oem_lag/before.yaml
rm -rf runs/oem_lag/before runs/oem_lag/after
$E evaluate --run runs/oem_lag/before --config runs/oem_lag/before.yaml > /dev/null 2>&1
$E evaluate --run runs/oem_lag/after --config pipelines/configs/oem_lag.yaml > /dev/null 2>&1
$PY - <<'PY' | tee runs/oem_lag/figures.txt
import json
fit = json.load(open("runs/oem_lag/oem_demo_spec.fit.json"))
lag = fit["fits"]["torque_lag_s"]
print(f"identified torque lag {lag['value']:.4f} s (true 0.3; R² {lag['r2']:.6f}), release "
      f"{fit['fits']['torque_release_lag_s']['value']:.3g} s, dead time {fit['fits']['torque_dead_time_s']['value']:.3g} s")
print(f"robust margin: before {fit['robust_margin_former_estimate_mps2']:.3f} m/s2, after {fit['robust_margin_mps2']:.3f} m/s2")
for name in ("before", "after"):
    eps = [json.loads(x) for x in open(f"runs/oem_lag/{name}/eval/episodes.jsonl")]
    ok = [e for e in eps if e["status"] == "ok"]
    m = [e["metrics"] for e in ok]
    mean = lambda k: sum(x[k] for x in m) / len(m)
    braked = sum(1 for e in ok if e["scenario"].get("lead_brakes"))
    print(f"baseline_ecbf {name:<6}: {len(ok)}/{len(eps)} episodes (distracted driver, {braked} with lead emergency "
          f"braking): a_rms {mean('a_rms'):.3f} m/s2, MPG {mean('mpg'):.2f}, collisions {sum(x['collisions'] for x in m)}, "
          f"infeasible steps {sum(x['infeasible_steps'] for x in m)}, min gap {min(x['z_min'] for x in m):.2f} m")
PY
