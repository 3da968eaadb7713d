"""The report pages (``DIR/index.html`` of a run and of a sweep) opened in a real browser:
Debian's headless Chromium, driven by playwright. Every image loads, the console stays
quiet, the tables hold what ``summary.json`` and ``sweep.csv`` hold (the files the page
shows, read here by the json and csv modules), a click on a header sorts, and a
screenshot is taken and is not blank."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from pycontrol.experiment.runner import run_scenario
from pycontrol.experiment.scenario import parse
from pycontrol.experiment.sweep import read_sweep_csv, run_sweep
from pycontrol.experiment.sweep_spec import load_sweep
from tools import missing

CHROMIUM = Path("/usr/bin/chromium")
#: A cheap run: model-based controllers and the default learned one on a short training.
RUN = {"path": {"kind": "circle", "centre": [0.28, 0.12], "radius": 0.02},
       "timing": {"law": "fixed_period", "period": 1.0},
       "limits": {"tau_max": [3.0, 3.0]},
       "controllers": {"compare": ["nominal", "mtd", "taught", "gnn"]},
       "training": {"path": {"kind": "training_curve", "centre": [0.28, 0.12], "radius": 0.01, "harmonic": 2},
                    "period": 0.5}}
SWEEP = """
[path]
kind = "circle"
centre = [0.28, 0.12]
radius = 0.02
[timing]
law = "fixed_period"
[limits]
tau_max = [3.0, 3.0]
[controllers]
compare = ["nominal", "mtd"]
[sweep.grid]
"timing.period" = [1.0]
"path.radius" = [0.01, 0.02]
"""


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.is_file():
        missing(f"{CHROMIUM} (Debian package chromium) is not installed")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        # the flags keep Chromium off the network this machine does not have
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        yield chromium
        chromium.close()


def open_page(browser, index: Path):
    """The page at ``index`` loaded, and the list its console messages and errors go to."""
    page = browser.new_page(viewport={"width": 1200, "height": 900})
    messages: list[str] = []
    page.on("console", lambda m: messages.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda e: messages.append(f"page error: {e}"))
    page.goto(index.as_uri())
    page.wait_for_load_state("load")
    return page, messages


def assert_images_load(page, folder: Path) -> None:
    images = page.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), i.complete,"
                           " i.naturalWidth, i.naturalHeight])")
    assert sorted(src for src, *_ in images) == sorted(p.name for p in folder.glob("*.png")), images
    for src, complete, width, height in images:
        assert complete and width > 0 and height > 0, f"{src} did not load"


def assert_screenshot_not_blank(page, path: Path) -> None:
    page.screenshot(path=str(path), full_page=True)
    pixels = imread(path)[..., :3]
    assert pixels.shape[0] >= 900 and pixels.shape[1] == 1200, pixels.shape
    assert pixels.std() > 0.05 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50


def column(page, table: str, header: str) -> list[str]:
    """The ``data-value`` of every cell of the column under ``header``, top to bottom."""
    return page.evaluate("""([table, header]) => {
        const t = document.getElementById(table);
        const i = Array.from(t.tHead.rows[0].cells).findIndex(c => c.textContent.trim() === header);
        if (i < 0) throw new Error("no column " + header);
        return Array.from(t.tBodies[0].rows).map(r => r.cells[i].dataset.value);
    }""", [table, header])


def test_a_runs_page_shows_its_metrics_pictures_coverage_and_training(tmp_path, browser, fmu, cache):
    result = run_scenario(parse(RUN, source="report"), fmu=fmu, cache=cache)
    folder = tmp_path / "run"
    written = result.write(folder)
    assert folder / "index.html" in written
    summary = json.loads((folder / "summary.json").read_text())
    page, messages = open_page(browser, folder / "index.html")
    assert_images_load(page, folder)
    assert {"contour.png", "error.png", "torque.png", "coverage.png"} <= {p.name for p in folder.glob("*.png")}
    plant = summary["plant"]["parameters"]  # the header says the plant's friction
    assert f"D1 = {plant['D1']:.4g}, D2 = {plant['D2']:.4g}" in page.content()
    # the metrics table is summary.json's, row by row
    names = page.evaluate("Array.from(document.querySelectorAll('#metrics tbody tr')).map(r => r.dataset.controller)")
    assert names == RUN["controllers"]["compare"]  # in the scenario's order (summary.json sorts its keys)
    shown = [float(v) for v in column(page, "metrics", "Cartesian E_rms [mm]")]
    assert shown == [summary["controllers"][n]["e_rms_cart_mm"] for n in names]
    inside = column(page, "metrics", "inside the training envelope")
    assert float(inside[names.index("gnn")]) == summary["controllers"]["gnn"]["coverage"]["inside"]
    assert page.locator("tr.saturated").count() == sum(c["saturated"] for c in summary["controllers"].values())
    # the training records: one block per round, each figure of the record in it
    assert page.locator("details.training").count() == sum(len(r) for r in summary["training"].values()) > 0
    patterns = summary["training"]["gnn"][0]["fit"]["joints"][0]["patterns"]
    assert page.get_by_text(f"fit.joints.0.patterns").count() == 1 and str(patterns) in page.content()
    # a click sorts by value, ascending, then descending
    page.get_by_role("columnheader", name="Cartesian E_rms [mm]").click()
    assert [float(v) for v in column(page, "metrics", "Cartesian E_rms [mm]")] == sorted(shown)
    page.get_by_role("columnheader", name="Cartesian E_rms [mm]").click()
    assert [float(v) for v in column(page, "metrics", "Cartesian E_rms [mm]")] == sorted(shown, reverse=True)
    assert_screenshot_not_blank(page, tmp_path / "run.png")
    assert messages == []


def test_a_sweeps_page_shows_its_plots_and_its_table_sortable(tmp_path, browser, fmu_path):
    (tmp_path / "grid.toml").write_text(SWEEP)
    out = tmp_path / "sweep"
    result = run_sweep(load_sweep(tmp_path / "grid.toml", fmu=fmu_path), out=out, fmu_path=fmu_path, workers=1,
                       progress=False)
    assert out / "index.html" in result.files
    rows = read_sweep_csv(out / "sweep.csv")
    page, messages = open_page(browser, out / "index.html")
    assert_images_load(page, out)
    assert any(p.name.startswith("e_rms_cart_mm") for p in out.glob("*.png"))
    cells = page.evaluate("Array.from(document.querySelectorAll('#sweep tbody tr'))"
                          ".map(r => Array.from(r.cells).map(c => c.textContent))")
    assert len(cells) == len(rows) == 4
    headers = page.evaluate("Array.from(document.querySelectorAll('#sweep thead th')).map(c => c.textContent)")
    assert headers == list(rows[0])
    for shown, row in zip(cells, rows):
        for value, (key, written) in zip(shown, row.items()):
            assert value == written or math.isclose(float(value), float(written), rel_tol=1e-3), (key, value, written)
    errors = [float(v) for v in column(page, "sweep", "e_rms_cart_mm")]
    page.get_by_role("columnheader", name="e_rms_cart_mm").click()
    assert [float(v) for v in column(page, "sweep", "e_rms_cart_mm")] == sorted(errors)
    assert_screenshot_not_blank(page, tmp_path / "sweep.png")
    assert messages == []
