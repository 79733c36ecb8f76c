"""The master's rules on a synthetic system (Python slots, no FMUs): the sweep's order and timing, the
element-order check for feedthrough chains, the stop condition, the refusals."""

from __future__ import annotations

import pytest

from ecoassist.ssp.master import run_system
from ecoassist.ssp.ssd import Component, Connection, Connector, SspError, SystemStructure


class Source:
    """A state-output component: its output after do_step(t, h) is t + h (a clock)."""

    feedthrough = False

    def __init__(self) -> None:
        self.y = 0.0

    def initialize(self, parameters, start_s):
        self.y = start_s

    def set(self, values):
        pass

    def get(self):
        return {"y": self.y}

    def do_step(self, t, h):
        self.y = t + h

    def close(self):
        pass


class Doubler:
    """A feedthrough component: y = 2 u at once; `alarm` once u reaches `limit`."""

    feedthrough = True

    def __init__(self, limit: float = 1e9) -> None:
        self.u, self.limit, self.steps = 0.0, limit, 0

    def initialize(self, parameters, start_s):
        self.limit = parameters.get("limit", self.limit)

    def set(self, values):
        self.u = values.get("u", self.u)

    def get(self):
        return {"y": 2.0 * self.u, "alarm": self.u >= self.limit}

    def do_step(self, t, h):
        self.steps += 1

    def close(self):
        pass


def _system(order: tuple[str, ...], parameters=None) -> SystemStructure:
    src = Component("Src", "resources/src.fmu", (Connector("y", "output", "Real"),))
    dbl = Component("Dbl", "resources/dbl.fmu", (Connector("u", "input", "Real"), Connector("y", "output", "Real"),
                                                  Connector("alarm", "output", "Boolean")))
    dbl2 = Component("Dbl2", "resources/dbl2.fmu", (Connector("u", "input", "Real"), Connector("y", "output", "Real"),
                                                    Connector("alarm", "output", "Boolean")))
    comps = {c.name: c for c in (src, dbl, dbl2)}
    cons = (Connection("Src", "y", "Dbl", "u"), Connection("Dbl", "y", "Dbl2", "u"))
    return SystemStructure("S", tuple(comps[n] for n in order), cons, parameters or {}, 0.0, 1.0)


def test_a_stepped_output_reaches_later_components_in_the_sweep_and_earlier_ones_at_the_next():
    slots = lambda: {"Src": Source(), "Dbl": Doubler(), "Dbl2": Doubler()}  # noqa: E731
    # the clock last (as the plant is): the doublers, read at t_k, see the clock of t_k
    res = run_system(_system(("Dbl", "Dbl2", "Src")), slots(), 0.25)
    assert list(res.columns["Src.y"]) == [0.25, 0.5, 0.75, 1.0]  # stepped, then read: t_k + h
    assert list(res.columns["Dbl.y"]) == [0.0, 0.5, 1.0, 1.5]
    assert list(res.columns["Dbl2.y"]) == [0.0, 1.0, 2.0, 3.0]
    # the clock first: they see its value after its step within the same sweep (Gauss-Seidel)
    res = run_system(_system(("Src", "Dbl", "Dbl2")), slots(), 0.25)
    assert list(res.columns["Dbl.y"]) == [0.5, 1.0, 1.5, 2.0]


def test_a_feedthrough_chain_against_the_element_order_is_refused():
    with pytest.raises(SspError, match="Dbl2 reads Dbl.y directly"):
        run_system(_system(("Dbl2", "Dbl", "Src")), {"Src": Source(), "Dbl": Doubler(), "Dbl2": Doubler()}, 0.25)


def test_the_stop_condition_ends_the_sweep_before_anything_after_it_steps():
    dbl, dbl2 = Doubler(), Doubler()
    src = Source()
    res = run_system(_system(("Dbl", "Dbl2", "Src"), {"Dbl.limit": 0.5}), {"Src": src, "Dbl": dbl, "Dbl2": dbl2},
                     0.25, stop_on="Dbl.alarm")
    assert res.stopped_by == "Dbl.alarm" and len(res.time_s) == 3  # the clock of t_2 = 0.5 sets it off
    assert dbl.steps == dbl2.steps == 2 and src.y == 0.5  # nothing stepped in the sweep of t_2


def test_a_parameter_of_no_component_is_refused():
    with pytest.raises(SspError, match="'Nope.x' names no component"):
        run_system(_system(("Src", "Dbl", "Dbl2"), {"Nope.x": 1.0}),
                   {"Src": Source(), "Dbl": Doubler(), "Dbl2": Doubler()}, 0.25)
