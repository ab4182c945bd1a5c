"""The HTML viewer in headless Chromium (Debian's ``chromium`` and ``chromium-driver``, via Selenium).

Skips, saying why, when Selenium, Chromium or chromedriver is missing; ``.ci/system-deps``
installs them in CI. Starts one browser for the module; each page is a ``file://`` URL.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from llmdr import (
    RunConfig,
    load_instance_set,
    random_instance,
    random_map,
    run_episode,
    warehouse_map,
)
from llmdr.render import RenderOptions, render_document
from test_render_scene import tiny_doc, write_trace

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--disable-dev-shm-usage", "--window-size=1400,1000",
)


def _find(names: tuple[str, ...]) -> str | None:
    return next((p for n in names if (p := shutil.which(n))), None)


@pytest.fixture(scope="module")
def driver() -> Iterator[Any]:
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')")
    browser = _find(BROWSERS)
    chromedriver = _find(("chromedriver",))
    if browser is None or chromedriver is None:
        pytest.skip("headless browser absent: apt-get install chromium chromium-driver (or run .ci/system-deps)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    profile = tempfile.mkdtemp(prefix="llmdr-chromium-")
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(chromedriver), options=opts)
    drv.set_page_load_timeout(30)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def open_page(driver: Any, path: Path) -> None:
    driver.get(path.resolve().as_uri())
    driver.find_element("id", "step-counter")


def counter_step(driver: Any) -> int:
    text = driver.find_element("id", "step-counter").text  # "step S / T"
    return int(text.split()[1])


def click_agent(driver: Any, agent: int) -> None:
    """Click the agent where the viewer draws it."""
    from selenium.webdriver.common.action_chains import ActionChains

    canvas = driver.find_element("id", "map")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", canvas)
    xy = driver.execute_script("return window.llmdrViewer.agentClientXY(arguments[0])", agent)
    rect = driver.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.left, r.top, r.width, r.height]", canvas)
    dx, dy = xy["x"] - (rect[0] + rect[2] / 2), xy["y"] - (rect[1] + rect[3] / 2)
    ActionChains(driver).move_to_element_with_offset(canvas, int(round(dx)), int(round(dy))).click().perform()


def severe_logs(driver: Any) -> list[str]:
    return [e["message"] for e in driver.get_log("browser") if e.get("level") == "SEVERE"]


FRAME_BUDGET_MS = 8.0
"""Median time to draw one frame (and flush it to pixels) at 1,024 agents and on the warehouse."""


def _data_dir() -> Path | None:
    env = os.environ.get("LLMDR_DATA")
    for c in [*([Path(env)] if env else []), Path(__file__).resolve().parents[2] / "shared" / "benchmarks"]:
        if (c / "paper100" / "warehouse_64agents.json").is_file():
            return c
    return None


def warehouse_doc() -> dict[str, Any]:
    """The paper's warehouse (161x63, 64 agents, instance 0 of ``LLMDR_DATA``'s paper100) with LLMDR;
    the generator's warehouse when the data is absent."""
    data = _data_dir()
    if data is not None:
        inst = load_instance_set(data / "paper100" / "warehouse_64agents.json", validate=False).instances[0]
    else:
        inst = random_instance(warehouse_map("warehouse-10-20-10-2-1"), 64, seed=3, max_steps=512)
    return run_episode(inst, RunConfig(method="llmdr", max_steps=inst.max_steps)).trajectory.to_dict()


def real_1024_doc(steps: int = 40, seed: int = 0) -> dict[str, Any]:
    """The learned policy with LLMDR on a generated 256x256 random map (density 0.2) with 1,024 agents:
    the first ``steps`` steps of a real run (its lower bound is far above that limit, which is wanted
    here: only the start of the episode is drawn)."""
    inst = random_instance(random_map(256, 256, 0.2, seed=seed), 1024, seed=seed, max_steps=steps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "the makespan lower bound exceeds max_steps"
        return run_episode(inst, RunConfig(method="llmdr", max_steps=steps)).trajectory.to_dict()


def _page(tmp_path_factory: pytest.TempPathFactory, name: str, doc: dict[str, Any]) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("viewer") / f"{name}.html"
    render_document(doc, out)
    return out, doc


@pytest.fixture(scope="module")
def large_page(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The paper's warehouse with LLMDR (see :func:`warehouse_doc`)."""
    return _page(tmp_path_factory, "warehouse", warehouse_doc())


@pytest.fixture(scope="module")
def page_1024(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    doc = real_1024_doc()
    assert len(doc["starts"]) == 1024 and len(doc["events"]) > 5
    return _page(tmp_path_factory, "agents1024", doc)


def group_centre(doc: dict[str, Any], event: int, group: int = 0) -> tuple[float, float]:
    """The centre (row, col) of a group's bounding box at its detection's first step."""
    e = doc["events"][event]
    cells = np.array([doc["paths"][a][e["step"]] for a in e["groups"][group]["agent_id"]])
    return tuple((cells.min(axis=0) + cells.max(axis=0)) / 2)  # type: ignore[return-value]


def click_detection(driver: Any, event: int, group: int | None = None) -> None:
    """Click a detection's row in the list (or one of its group chips)."""
    css = f"#detection-list tr.det[data-event='{event}']" + ("" if group is None else f" .grp[data-group='{group}']")
    el = driver.find_element("css selector", css)
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", el)
    el.click()


def median_frame_ms(driver: Any, frames: int = 40) -> float:
    return float(np.median(driver.execute_script("return window.llmdrViewer.timeFrames(arguments[0])", frames)))


def test_viewer_plays_steps_and_shows_an_agent(driver: Any, large_page: tuple[Path, dict], tmp_path: Path):
    from selenium.webdriver.support.ui import WebDriverWait

    path, doc = large_page
    open_page(driver, path)
    assert driver.find_element("id", "step-counter").text == f"step 0 / {doc['steps']}"
    driver.find_element("id", "play").click()
    WebDriverWait(driver, 10).until(lambda d: counter_step(d) >= 5)
    driver.find_element("id", "play").click()  # pause
    paused = counter_step(driver)
    assert driver.find_element("id", "play").text == "Play"
    assert counter_step(driver) == paused

    event = doc["events"][0]
    agent = event["groups"][0]["agent_id"][0]
    driver.execute_script("window.llmdrViewer.seek(arguments[0])", event["step"] + 1)
    click_agent(driver, agent)
    details = driver.find_element("id", "details")
    assert details.find_element("tag name", "h2").text == f"Agent {agent}"
    assert f"goal ({doc['goals'][agent][0]}, {doc['goals'][agent][1]})" in details.text
    assert f"loop {event['loop']} · steps {event['step']}–{event['step'] + event['resolved_steps']}" in details.text
    assert event["roles"][str(agent)] in details.text

    shot = tmp_path / "viewer.png"
    assert driver.save_screenshot(str(shot)) and shot.stat().st_size > 10_000
    assert severe_logs(driver) == []


@pytest.mark.parametrize("which", ["large_page", "page_1024"])
def test_a_detection_click_centres_its_group_plays_it_and_frames_stay_fast(driver: Any, which: str, request: Any):
    from selenium.webdriver.support.ui import WebDriverWait

    path, doc = request.getfixturevalue(which)
    open_page(driver, path)
    assert median_frame_ms(driver) <= FRAME_BUDGET_MS  # at "fit", every agent drawn
    rows = driver.find_elements("css selector", "#detection-list tr.det")
    assert len(rows) == len(doc["events"])
    i = min(2, len(doc["events"]) - 1)
    e = doc["events"][i]
    assert rows[i].text.split()[0] == str(e["step"])
    click_detection(driver, i)
    view = driver.execute_script("return window.llmdrViewer.view()")
    assert view["zoomed"] and view["cell"] >= 16
    row, col = group_centre(doc, i)
    assert abs(view["centre"][0] - row) < 0.01 and abs(view["centre"][1] - col) < 0.01
    WebDriverWait(driver, 10).until(lambda d: counter_step(d) == e["step"] + e["resolved_steps"]
                                    and d.find_element("id", "play").text == "Play")  # played to its end, then stopped
    assert driver.find_element("id", "minimap").is_displayed()
    assert median_frame_ms(driver) <= FRAME_BUDGET_MS  # zoomed in, numbers and badges drawn
    assert severe_logs(driver) == []


def test_follow_keeps_the_active_group_in_view(driver: Any, page_1024: tuple[Path, dict]):
    path, doc = page_1024
    open_page(driver, path)
    driver.find_element("id", "follow").click()
    e = doc["events"][5]
    driver.execute_script("window.llmdrViewer.seek(arguments[0])", e["step"])
    view = driver.execute_script("return window.llmdrViewer.view()")
    row, col = group_centre(doc, 5)
    assert view["cell"] >= 16 and abs(view["centre"][0] - row) < 0.01 and abs(view["centre"][1] - col) < 0.01
    assert driver.find_element("id", "window-status").text.startswith(f"resolving: loop {e['loop']}")


def test_viewer_shows_the_llm_prompt_lines_and_answer(driver: Any, tmp_path: Path):
    doc = tiny_doc()
    trace = write_trace(tmp_path / "trace.jsonl", doc)
    page = render_document(doc, tmp_path / "tiny.html", RenderOptions(trace=trace)).path
    open_page(driver, page)
    driver.execute_script("window.llmdrViewer.seek(2)")
    assert driver.find_element("id", "window-status").text.startswith("resolving: loop 1 · decided by llm")
    click_agent(driver, 0)
    details = driver.find_element("id", "details")
    assert details.find_element("tag name", "h2").text == "Agent 0"
    prompts = [p.text for p in details.find_elements("css selector", "pre.prompt-lines")]
    replies = [p.text for p in details.find_elements("css selector", "pre.reply")]
    assert prompts and prompts[0].startswith("Agent 0, Goal: [0, 4], (Position: [0, 1], Not arrived)")
    assert replies[0] == '[{"agent_id": [0, 1], "solution": "leader"}]'
    click_agent(driver, 2)  # never in a group, only in the prompt's example line
    assert "Never part of a deadlock group" in driver.find_element("id", "details").text
    driver.save_screenshot(str(tmp_path / "tiny.png"))
    assert severe_logs(driver) == []
