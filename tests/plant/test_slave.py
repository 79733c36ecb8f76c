"""Each instance's messages reach its own callbacks, whichever instance was created last, and one
whose callbacks are gone no longer reaches them (fmpy's logger proxy keeps one Python logger per
process; plant/slave.py dispatches on the componentEnvironment)."""

from __future__ import annotations

import gc

import pytest
from fmpy.fmi1 import FMICallException

from ecoassist.plant.archive import open_fmu
from ecoassist.plant.slave import callbacks, slave_of


def _refused_set(slave) -> None:
    with pytest.raises(FMICallException):
        slave.setReal([10**6], [0.0])  # an unknown value reference: the runtime logs an error


def test_messages_reach_the_instance_that_logged_them(truck_fmu):
    with open_fmu(truck_fmu) as opened:
        got_a: list[str] = []
        got_b: list[str] = []
        a, b = slave_of(opened, "a"), slave_of(opened, "b")
        cb_a = callbacks(got_a.append)
        a.instantiate(callbacks=cb_a)
        cb_b = callbacks(got_b.append)  # registered last
        b.instantiate(callbacks=cb_b)
        _refused_set(a)
        assert len(got_a) == 1 and got_a[0].startswith("[Error]") and "unknown value reference" in got_a[0]
        assert got_b == []
        b.freeInstance()
        del b, cb_b
        gc.collect()
        _refused_set(a)  # the last registered callbacks are gone: no crash, still a's
        assert len(got_a) == 2 and got_b == []
        a.freeInstance()
