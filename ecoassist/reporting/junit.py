"""Requirement verdicts as JUnit XML, so that CI shows them as test results: one testcase per requirement,
<failure> for FAIL, <error> for ERROR, <skipped> for MISSING."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from datetime import UTC, datetime

from ecoassist.reporting.requirements import ERROR, FAIL, MISSING, Verdict


def render(verdicts: list[Verdict], suite_name: str) -> str:
    n = {s: sum(v.status == s for v in verdicts) for s in (FAIL, ERROR, MISSING)}
    suites = ET.Element("testsuites", name="ecoassist", tests=str(len(verdicts)), failures=str(n[FAIL]),
                        errors=str(n[ERROR]), skipped=str(n[MISSING]))
    suite = ET.SubElement(suites, "testsuite", name=suite_name, tests=str(len(verdicts)), failures=str(n[FAIL]),
                          errors=str(n[ERROR]), skipped=str(n[MISSING]), time="0",
                          timestamp=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S"))
    for v in verdicts:
        case = ET.SubElement(suite, "testcase", classname=f"ecoassist.requirements.{suite_name}",
                             name=f"{v.id}: {v.text}", time="0")
        if v.status == FAIL:
            ET.SubElement(case, "failure", message=v.evidence, type="RequirementFailed").text = v.evidence
        elif v.status == ERROR:
            ET.SubElement(case, "error", message=v.evidence, type="EvidenceError").text = v.evidence
        elif v.status == MISSING:
            ET.SubElement(case, "skipped", message=f"MISSING: {v.evidence}")
        ET.SubElement(case, "system-out").text = f"{v.status}: {v.evidence}"
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"
