"""The summary ``calib identify`` prints: lengths in the unit their magnitude reads best in, parameters
identified or absorbed.
"""

from __future__ import annotations

import calib
import calib._util.files


def test_summary_units_by_magnitude_and_identified_or_absorbed(calibration):
    """The summary listed tool.y as identified and as absorbed ('x-702'); noise '2.29e+03 um'."""
    import dataclasses

    from calib._util.text import length

    result = calib.load_calibration(calibration).result
    assert [length(v) for v in (2.29e-3, 1.6, 3.2e-5, 4e-10, 0.0)] == ["2.29 mm", "1.6 m", "32 um", "0.4 nm", "0 m"]
    nat = dict(result.identifiability)
    nat["absorbed_by"] = {**nat["absorbed_by"], "tool.y": {"joint2.rz": -702.0}}
    params = [dataclasses.replace(p, value=p.value + (1e-3 if p.name == "tool.y" else 0.0))
              for p in result.parameters]
    text = calib.summary(dataclasses.replace(result, identifiability=nat, noise_estimate=2.29e-3, parameters=params))
    table, aliases = text.split("determined only in combination")
    assert "noise estimate 2.29 mm" in table and "e+0" not in text
    assert "tool.y" not in table and "tool.y" in aliases
