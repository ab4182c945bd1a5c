"""The HTML viewer in headless Chromium (Debian's ``chromium`` and ``chromium-driver``, via Selenium).

Skips, saying why, when Selenium, Chromium or chromedriver is missing; ``.ci/system-deps``
installs them in CI. Starts one browser for the module; each page is a ``file://`` URL.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from llmdr import RunConfig, random_instance, run_episode, warehouse_map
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


@pytest.fixture(scope="module")
def large_page(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A 161x63 warehouse, 64 agents, held to 512 steps (as in the raster timings test)."""
    inst = random_instance(warehouse_map("warehouse-10-20-10-2-1"), 64, seed=3, max_steps=512)
    doc = run_episode(inst, RunConfig(method="llmdr", max_steps=512)).trajectory.to_dict()
    doc["paths"] = [p + [p[-1]] * (513 - len(p)) for p in doc["paths"]]
    doc["steps"] = 512
    out = tmp_path_factory.mktemp("viewer") / "large.html"
    render_document(doc, out)
    return out, doc


def test_viewer_plays_steps_and_shows_an_agent(driver: Any, large_page: tuple[Path, dict], tmp_path: Path):
    from selenium.webdriver.support.ui import WebDriverWait

    path, doc = large_page
    open_page(driver, path)
    assert driver.find_element("id", "step-counter").text == "step 0 / 512"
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


def test_viewer_does_not_stall_on_a_large_episode(driver: Any, large_page: tuple[Path, dict]):
    open_page(driver, large_page[0])
    per_frame_ms = driver.execute_script(
        "const v = window.llmdrViewer, t0 = performance.now();"
        "for (let i = 0; i < 100; i++) v.seek((i * 37) % 513);"
        "return (performance.now() - t0) / 100;"
    )
    assert per_frame_ms < 50, f"{per_frame_ms:.1f} ms per frame"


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
