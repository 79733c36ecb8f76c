"""A run that exported an assistant FMU (`ecoassist export-controller`) lists its GUID and sha256."""

from __future__ import annotations

import json

from ecoassist.reporting.content import _cover
from ecoassist.reporting.data import load_run


def test_the_cover_lists_each_exported_assistant(tmp_path):
    (tmp_path / "exports").mkdir()
    (tmp_path / "exports" / "assistant.json").write_text(json.dumps(
        {"fmu": "out/assistant.fmu", "guid": "{1234}", "sha256": "ab" * 32, "policy_sha256": "cd" * 32}))
    rows = {r[0]: r[1] for r in _cover(load_run(tmp_path)).rows}
    assert rows["Exported assistant assistant.fmu"].startswith(f"GUID {{1234}}, sha256 {'ab' * 32}")
    assert not any(k.startswith("Exported") for k in {r[0] for r in _cover(load_run(tmp_path / "none")).rows})
