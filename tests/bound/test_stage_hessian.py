"""The Tier B NLP's Lagrangian Hessian assembled from one stage's (ecoassist/bound/stage_hessian.py, compiled
by gcc) against CasADi's own Hessian of the whole NLP, at random points and multipliers: the assembly (which
variable each stage input reads, the scales, the shift rows' part, the upper triangle) must be exact."""

from dataclasses import replace

import casadi as ca
import numpy as np

from ecoassist.bound.ocp import Build, Ocp, OcpCase, OcpReward, Truck, ecbf_rows
from ecoassist.models.truck import TruckModel
from ecoassist.pipelines.assembly import make_filter, vehicle_of
from ecoassist.pipelines.cli import DEFAULT_CONFIG
from ecoassist.pipelines.config import load_experiment
from ecoassist.world.driver import driver_preset
from ecoassist.world.reward import RewardScales


def test_the_assembled_hessian_is_casadi_s(tmp_path):
    cfg = load_experiment(DEFAULT_CONFIG)
    spec, params = vehicle_of(cfg)
    mass, n, K = 7500.0, 5, 3
    t = np.arange(K * n + 1) * 0.1
    # a lead that brakes: the ECBF rows and the IDM's approach term are active parts of the Lagrangian
    case = replace(OcpCase.of(30.0 + 8.0 * t - 0.5 * t**2, 8.0 - t, 0.1, n, 30.0, mass, v0=7.0, gear0=3),
                   torque_prev=800.0, shift_prev=0.4, w_prev=np.r_[0.0, 0.0, 0.6, 0.4, np.zeros(6)])
    args = (Truck(TruckModel.from_parameters(params), spec.brake_limit_nm(mass), 2), case,
            driver_preset("conscientious"), OcpReward(RewardScales.for_vehicle(cfg.reward, spec), (1.0, 0.5, 0.9)),
            ecbf_rows(make_filter(cfg.ecbf, spec, 0.1).equations))
    theirs = Ocp(*args, build=Build(expand=True)).solver.get_function("nlp_hess_l")
    ocp = Ocp(*args, build=Build(expand=True, stage_hessian=True, library_dir=str(tmp_path)))
    ours = ocp.solver.get_function("nlp_hess_l")
    assert list(tmp_path.glob("*.so")), "the stage's Hessian is not compiled"
    rng = np.random.default_rng(1)
    for eps, strict in ((0.3, False), (0.01, True)):
        x = rng.uniform(0.05, 0.95, theirs.size1_in(0))
        lam_g = rng.normal(size=theirs.size1_in(3))
        a = ca.DM(theirs(x, ocp._params(eps, strict), 0.8, lam_g)).full()
        b = ca.DM(ours(x, ocp._params(eps, strict), 0.8, lam_g)).full()
        assert np.allclose(np.tril(b, -1), 0.0)
        assert np.abs(a - b).max() <= 1e-9 * max(1.0, np.abs(a).max())
