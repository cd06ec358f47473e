"""The HTML report renders in headless Chromium with every figure decoded; the PNGs are readable."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli.main import main
from report_inputs import make_inputs

CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium"), shutil.which("chromium-browser"),
                             shutil.which("google-chrome")) if p and Path(p).exists()), None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
         "--disable-extensions", "--enable-logging=stderr", "--v=0"]

# Appended to a copy of the page only: it records in the title whether every image decoded.
PROBE = """<script>
window.addEventListener('load', () => {
  const imgs = Array.from(document.images);
  const bad = imgs.filter(i => !(i.complete && i.naturalWidth > 0));
  document.title = 'PROBE images=' + imgs.length + ' broken=' + bad.length;
});
</script>"""


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("html")
    trials, ratings, _ = make_inputs(root)
    out = root / "report"
    assert main(["report", "--ratings", str(ratings), "--scores", *trials, "--out", str(out),
                 "--title", "Synthetic browser test", "--bootstrap", "100"]) == 0
    return out


def _chromium(*args: str, timeout: int = 120) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *FLAGS, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")
def test_report_html_renders_in_chromium(report, tmp_path):
    html = (report / "report.html").read_text()
    assert "<script" not in html and not re.search(r"(src|href)=\"(https?:)?//", html)
    n_figures = len(list((report / "figures").glob("*.png")))
    probe = tmp_path / "probe.html"
    probe.write_text(html.replace("</body>", PROBE + "\n</body>"))
    res = _chromium("--virtual-time-budget=5000", "--dump-dom", probe.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"PROBE images={n_figures} broken=0" in res.stdout, res.stdout[:500]
    assert "Synthetic browser test" in res.stdout and "Krippendorff" in res.stdout
    assert not re.search(r"CONSOLE.*(Uncaught|Failed to load|Refused)", res.stderr), res.stderr[-2000:]

    shot = tmp_path / "shot.png"
    res = _chromium("--window-size=1280,2000", f"--screenshot={shot}", (report / "report.html").as_uri())
    assert res.returncode == 0 and shot.exists(), res.stderr[-2000:]
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape == (2000, 1280) and img.std() > 10  # not a blank page


@pytest.mark.slow
def test_figure_pngs_are_readable(report):
    import csv

    from PIL import Image

    pngs = sorted((report / "figures").glob("*.png"))
    # the ratings bars and one trajectory-fit figure per fitted metric (fits.csv), and nothing else
    with open(report / "fits.csv") as f:
        metrics = {row["metric"] for row in csv.DictReader(f)}
    assert {p.name for p in pngs} == {"ratings.png", *(f"fits_{m}.png" for m in metrics)} and len(metrics) >= 2
    for p in pngs:
        with Image.open(p) as im:
            assert im.format == "PNG"
            w, h = im.size
            assert w >= 800 and h >= 500, (p.name, im.size)
            px = np.asarray(im.convert("L"), dtype=float)
        assert px.std() > 10, p.name  # not blank
        assert (px < 200).mean() > 0.01, p.name  # enough ink: axes, text, bars, points
