"""The report in a real browser: headless Chromium opens a copy of ``report.html`` (with a checking
script put before and after its content) and the test checks that every image decodes, that nothing
is fetched but the page's own ``data:`` images (every host name also made unresolvable) and that the
page logs no console error.

Skipped, with the reason, when no Chromium is installed (``apt-get install chromium``)."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import calib
from calib.cli.entry import main

BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome", "chrome") if shutil.which(b)), None)
pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium installed (apt-get install chromium)")

#: Put first in <head>: records errors and console.error calls before the page's own content runs.
_BEFORE = """<script>window.__errors = [];
window.addEventListener("error", e => window.__errors.push(String(e.message || e.target && e.target.src)), true);
const __ce = console.error; console.error = (...a) => { window.__errors.push(a.join(" ")); __ce(...a); };</script>"""
#: Put last in <body>: once loaded, writes what it found into <pre id="calib-check">.
_AFTER = """<script>window.addEventListener("load", () => {
  const imgs = Array.from(document.images);
  const res = performance.getEntriesByType("resource").map(r => r.name);
  const out = {images: imgs.length, broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt),
               fetched: res.filter(n => !n.startsWith("data:")), errors: window.__errors,
               headings: Array.from(document.querySelectorAll("h2")).map(h => h.textContent.split(" (")[0]),
               text: document.body.innerText};
  const pre = document.createElement("pre"); pre.id = "calib-check"; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});</script>"""


def test_report_in_headless_chromium(tmp_path):
    """The page as a browser shows it: every image, nothing fetched, no error; and (round 3, item 13)
    the chosen model with the cross-validation table, the warnings, the outliers, and one view of
    what is determined (the identifiable table is what parameters.png draws)."""
    robot = calib.load_robot(robot="scara")
    meas = calib.simulate(robot, 25, grid=(5, 5, 1), errors="seed", noise=1e-5)
    position = meas.position.copy()
    position[3] += [5e-3, 0.0, 0.0]  # an outlier
    q = meas.q.copy()
    lo = robot.joint_limits(["joint1"])[0][0]
    assert q[0, 0] == lo
    q[0, 0] = lo - 1e-6  # a warning: beyond its limit by 1 urad
    data, cal = tmp_path / "m.npz", tmp_path / "cal"
    np.savez(data, q=q, joint_names=np.array(meas.joint_names), position=position)
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(cal)]) == 0
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "http://" not in page and "https://" not in page
    probe = tmp_path / "probe.html"
    probe.write_text(page.replace("<head>", "<head>" + _BEFORE, 1).replace("</body>", _AFTER + "</body>", 1))
    profile = tmp_path / "profile"
    cmd = [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
           "--disable-sync", "--disable-component-update", f"--user-data-dir={profile}",
           "--host-resolver-rules=MAP * ~NOTFOUND", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    found = re.search(r'<pre id="calib-check">(.*?)</pre>', run.stdout, re.S)
    assert found, run.stdout[-2000:]
    check = json.loads(html.unescape(found.group(1)))
    assert check["images"] == 5 and check["broken"] == [], check
    assert check["fetched"] == [] and check["errors"] == [], check
    headings = check["headings"]
    for h in ("model choice", "warnings", "outliers", "identifiable parameters", "not determined by the "
              "identification campaign", "parameters"):
        assert h in headings, headings
    text = check["text"]
    assert "outside its limits" in text and "chosen" in text and ": 3" in text.split("outliers")[-1][:300]
    result = calib.load_calibration(cal).result
    shown = {p.name for p in result.parameters if p.identifiable}
    table = page.split("<h2>identifiable parameters")[1].split("</table>")[0]
    assert set(re.findall(r"<tr><td>([^<]+)</td>", table)) == shown  # what parameters.png draws, and base, tool
    console = [line for line in run.stderr.splitlines() if "CONSOLE" in line and "ERROR" in line.upper()]
    assert console == [], console
