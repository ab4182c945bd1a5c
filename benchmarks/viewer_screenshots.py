"""Screenshots of the HTML viewer for the README, and its frame times, from real runs.

Two runs with ``--method llmdr``:

- ``docs/viewer-1024.png``: 1,024 agents on a 256x256 random map (10 % obstacles, seed 0), 40 steps;
- ``docs/viewer-warehouse.png``: the paper's warehouse (161x63, 64 agents, paper100 instance 0 from
  ``$LLMDR_DATA``; the generator's warehouse when the data is absent).

For each, the viewer is opened in headless Chromium, a detection is clicked in the list (the one
with the most agents), the view zooms to its group and plays its resolution; the picture is taken
one step into it. Printed: the median time to draw a frame (drawn and flushed to pixels) at "fit"
and zoomed in, over 60 frames each. The 1,024-agent run first computes 1,024 distance fields
(tens of seconds on a 2-core machine).

Usage: ``python benchmarks/viewer_screenshots.py [--out docs]`` (needs selenium, chromium and
chromedriver, as ``tests/test_render_browser.py``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from llmdr import RunConfig, load_instance_set, random_instance, random_map, run_episode, warehouse_map
from llmdr.render import render_document

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars",
         "--window-size=1400,1000")
FRAMES = 60


def data_dir() -> Path | None:
    """``$LLMDR_DATA``, else ``../shared/benchmarks`` next to the checkout, when it holds paper100."""
    env = os.environ.get("LLMDR_DATA")
    for c in [*([Path(env)] if env else []), Path(__file__).resolve().parents[2] / "shared" / "benchmarks"]:
        if (c / "paper100" / "warehouse_64agents.json").is_file():
            return c
    return None


def run_1024() -> dict[str, Any]:
    """1,024 agents on a 256x256 random map, 40 steps of LLMDR."""
    inst = random_instance(random_map(256, 256, 0.1, seed=0), 1024, seed=0, max_steps=40)
    return run_episode(inst, RunConfig(method="llmdr", max_steps=40)).trajectory.to_dict()


def run_warehouse() -> dict[str, Any]:
    """The paper's warehouse instance 0 with 64 agents (the generator's warehouse without the data)."""
    data = data_dir()
    if data is not None:
        inst = load_instance_set(data / "paper100" / "warehouse_64agents.json", validate=False).instances[0]
    else:
        inst = random_instance(warehouse_map("warehouse-10-20-10-2-1"), 64, seed=3, max_steps=512)
    return run_episode(inst, RunConfig(method="llmdr", max_steps=inst.max_steps)).trajectory.to_dict()


def browser(profile: str) -> Any:
    """Headless Chromium through chromedriver.

    Raises:
        RuntimeError: when chromium or chromedriver is missing.
    """
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    binary = next((p for n in BROWSERS if (p := shutil.which(n))), None)
    driver = shutil.which("chromedriver")
    if binary is None or driver is None:
        raise RuntimeError("needs chromium and chromedriver (apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(driver), options=opts)


def biggest_event(doc: dict[str, Any]) -> int:
    """The detection with the most agents in its first group (the first such one)."""
    sizes = [len(e["groups"][0]["agent_id"]) if e["groups"] else 0 for e in doc["events"]]
    return sizes.index(max(sizes))


def median_ms(drv: Any) -> float:
    return statistics.median(drv.execute_script("return window.llmdrViewer.timeFrames(arguments[0])", FRAMES))


def shoot(drv: Any, page: Path, doc: dict[str, Any], png: Path) -> tuple[float, float, int]:
    """Open ``page``, time frames at fit, click a detection, time frames zoomed, screenshot one step in.

    Returns:
        (median ms at fit, median ms zoomed, the event clicked).
    """
    drv.get(page.resolve().as_uri())
    fit_ms = median_ms(drv)
    i = biggest_event(doc)
    row = drv.find_element("css selector", f"#detection-list tr.det[data-event='{i}']")
    drv.execute_script("arguments[0].scrollIntoView({block: 'center'})", row)
    row.click()
    time.sleep(0.15)
    drv.execute_script("window.llmdrViewer.pause()")
    zoom_ms = median_ms(drv)
    e = doc["events"][i]
    drv.execute_script("window.llmdrViewer.seek(arguments[0])", min(e["step"] + 1, doc["steps"]))
    drv.execute_script("window.scrollTo(0, 0)")
    drv.save_screenshot(str(png))
    return fit_ms, zoom_ms, i


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    runs = {"viewer-warehouse": run_warehouse(), "viewer-1024": run_1024()}
    profile = tempfile.mkdtemp(prefix="llmdr-shots-")
    drv = browser(profile)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for name, doc in runs.items():
                page = render_document(doc, Path(tmp) / f"{name}.html").path
                png = args.out / f"{name}.png"
                fit_ms, zoom_ms, i = shoot(drv, page, doc, png)
                e = doc["events"][i]
                print(f"{png}: {doc['instance']}, {len(doc['paths'])} agents, {doc['steps']} steps, "
                      f"{len(doc['events'])} detections; clicked loop {e['loop']} (step {e['step']}); "
                      f"frame {fit_ms:.2f} ms at fit, {zoom_ms:.2f} ms zoomed (median of {FRAMES})")
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    main()
