"""The viewer page, driven in headless Chromium against the real server on loopback."""

from __future__ import annotations

import base64
import io
import json
import socket
import threading
import time
from pathlib import Path

import httpx2
import numpy as np
import pytest
import uvicorn
from PIL import Image
from playwright.sync_api import sync_playwright

from engine.motion import Motion
from engine.skeleton import Skeleton
from service.app import create_app
from service.registry import Registry
from service.routers.courses import DEFAULT_COURSES_DIR
from service.settings import Settings

CHROMIUM = Path("/usr/bin/chromium")  # Debian's package; .ci/run installs it
CHROMIUM_ARGS = [
    "--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",  # software WebGL without a GPU
    "--disable-dev-shm-usage",  # containers often have a tiny /dev/shm
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory, default_library):
    """The real app under uvicorn on a free loopback port, with its own library and cache folders;
    its `default` library is the session's (built once for all tests)."""
    root = tmp_path_factory.mktemp("viewer-server")
    settings = Settings(library_dir=root / "libraries", cache_dir=root / "cache")
    registry = Registry(settings, default_factory=lambda cache_dir: default_library)
    app = create_app(settings, registry=registry)
    config = uvicorn.Config(app, host="127.0.0.1", port=free_port(), log_level="warning")
    uv = uvicorn.Server(config)
    thread = threading.Thread(target=uv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not uv.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the server did not start")
        time.sleep(0.05)
    yield f"http://127.0.0.1:{config.port}"
    uv.should_exit = True
    thread.join(timeout=10)


@pytest.fixture(scope="module")
def browser():
    assert CHROMIUM.exists(), "install Debian's chromium (apt-get install chromium), as .ci/run does"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    """A fresh page on `/?course=` (an empty path, no walk yet), recording everything it logs as an error."""
    context = browser.new_context(viewport={"width": 900, "height": 560})
    pg = context.new_page()
    pg.errors = []
    pg.on("console", lambda m: pg.errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.errors.append(f"pageerror: {e}"))
    pg.on("requestfailed", lambda r: pg.errors.append(f"request failed: {r.url}"))
    pg.goto(server + "/?course=")
    pg.wait_for_function("document.querySelectorAll('#course option').length > 1", timeout=10_000)
    yield pg
    context.close()


def wait_for_walk(pg, after: int) -> None:
    """Until the page has shown the answer to a walk request sent after walk number `after`."""
    pg.wait_for_function(
        f"Number(document.body.dataset.walkId) > {after} && document.body.dataset.walkState !== 'loading'",
        timeout=20_000,
    )
    assert pg.evaluate("document.body.dataset.walkState") == "ready", pg.inner_text("#status")


def flatten(metrics: dict, prefix: str = "") -> dict:
    """Nested metrics as dotted names -> scalars, the way the page lists them."""
    out = {}
    for key, value in metrics.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out.update(flatten(value, name))
        elif value is None or isinstance(value, (int, float, str, bool)):
            out[name] = value
    return out


def canvas_pixels(pg) -> np.ndarray:
    """What the WebGL canvas holds once the page has drawn its current state (read back as a PNG)."""
    pg.evaluate("new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(done)))")
    url = pg.evaluate("document.getElementById('view').toDataURL('image/png')")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"), dtype=int)


def shortest_course(server: str) -> dict:
    courses = httpx2.get(server + "/v1/courses").json()["courses"]
    assert courses, f"no example courses in {DEFAULT_COURSES_DIR}"
    return min(courses, key=lambda c: c["footstep_count"])


def test_page_walks_a_course_and_shows_the_apis_metrics(page, server):
    course = shortest_course(server)
    page.select_option("#course", course["name"])
    wait_for_walk(page, 0)

    # the same request straight to the API
    body = httpx2.get(f"{server}/v1/courses/{course['name']}").json()
    library = page.input_value("#library")
    request = {
        "footsteps": body["footsteps"], "fps": body.get("fps", 60), "format": "json",
        "foot_locking": True, "strict": bool(body.get("strict", False)), "terrain": body.get("terrain"),
    }
    api = httpx2.post(f"{server}/v1/libraries/{library}/walk", json=request, timeout=60).json()

    cells = page.evaluate(
        "[...document.querySelectorAll('#metrics td.value')].map((c) => [c.id, c.dataset.metric, c.dataset.value, c.textContent])"
    )
    shown = {name: json.loads(value) for _, name, value, _ in cells}
    expected = flatten(api["metrics"])
    assert expected, "the API answered no metrics"
    assert set(shown) == set(expected)
    for name, value in expected.items():
        assert shown[name] == (value if value is None or isinstance(value, str) else pytest.approx(value, rel=1e-12)), name
    units = {"_deg_s": "°/s", "_m": " cm", "_deg": "°", "_s": " s"}  # the name's unit suffix -> the unit shown
    for cell_id, name, value, text in cells:
        assert cell_id == "metric-" + "".join(c if c.isalnum() or c in "_-" else "-" for c in name)  # stable ids
        assert text.strip(), name
        suffix = next((s for s in units if name.endswith(s)), None)
        if suffix is not None and json.loads(value) is not None:
            assert text.endswith(units[suffix]), (name, text)
    labels = page.evaluate("[...document.querySelectorAll('#metrics tr')].map((r) => r.cells[0].textContent)")
    assert "join angular speed max" in labels and "duration" in labels, labels
    assert any("footprint" in name for name in shown) and any("skate" in name for name in shown)
    assert page.evaluate("window.stopyViewer.walk.frame_count") == api["frame_count"]

    # the page's forward kinematics put every joint where the engine's do
    joints = api["skeleton"]["joints"]
    skeleton = Skeleton([j["name"] for j in joints], [j["parent"] for j in joints], [j["offset"] for j in joints])
    engine_positions = Motion(skeleton, api["fps"], api["root_positions"], api["rotations"]).global_positions()
    for frame in np.linspace(0, api["frame_count"] - 1, 5).astype(int):
        page_positions = np.array(page.evaluate(f"window.stopyViewer.jointPositions({frame})"))
        assert np.allclose(page_positions, engine_positions[frame], atol=1e-4), frame
    assert page.locator("#metrics tr.key-metric").count() >= 2

    # the canvas draws, and the drawing changes as the walk plays (a still camera: only the walk moves)
    assert page.evaluate("window.stopyViewer.playing")
    page.uncheck("#follow")
    page.evaluate("window.stopyViewer.setTime(0.1)")
    t0 = page.evaluate("window.stopyViewer.time")
    first = canvas_pixels(page)
    page.wait_for_function(f"window.stopyViewer.time > {t0} + 0.4 || window.stopyViewer.time < {t0}", timeout=10_000)
    second = canvas_pixels(page)
    background = first[2, 2]
    assert (np.abs(first - background).sum(-1) > 30).mean() > 0.05, "the canvas looks empty"
    changed = (np.abs(first - second).sum(-1) > 30).sum()
    assert changed > 300, f"only {changed} pixels changed while the walk played"

    assert page.errors == []


def test_clicking_the_ground_adds_alternating_footsteps_and_walks_them(page, server):
    page.uncheck("#follow")
    # look down the +X axis from behind, so the path below heads +X (yaw 90°)
    page.evaluate("Object.assign(window.stopyViewer.camera, {yaw: -Math.PI / 2, pitch: 0.7, distance: 4, target: [1, 0, 0]})")
    wanted = [[0.0, 0.0, -0.1], [0.6, 0.0, 0.1], [1.2, 0.0, -0.1], [1.8, 0.0, 0.1]]
    for k, point in enumerate(wanted):
        n = int(page.evaluate("document.body.dataset.walkId"))
        x, y = page.evaluate(f"window.stopyViewer.screenPoint({point})")
        page.mouse.click(x, y)
        steps = json.loads(page.input_value("#footsteps"))["footsteps"]
        assert len(steps) == k + 1
        # the click lands where it was aimed (picking inverts the projection), to within a pixel or so
        assert np.allclose(steps[-1]["position"], point, atol=0.02), (steps[-1]["position"], point)
    assert [s["foot"] for s in steps] == ["left", "right", "left", "right"]
    # headings follow the path: the camera's heading first, then from each foot's previous print
    assert [s["yaw_deg"] for s in steps] == pytest.approx([90, 90, 90, 90], abs=2.5)
    wait_for_walk(page, n)  # three or more footsteps: the page asked for the walk on its own
    walked = page.evaluate("window.stopyViewer.walk.steps.map((s) => s.footstep)")
    assert walked[-1] == len(wanted) - 1, walked  # the walk goes all the way to the last click

    # at the end of the walk the first two prints lie behind the character, drawn in their foot's colour
    page.evaluate("window.stopyViewer.pause(); window.stopyViewer.setTime(1e9)")
    pixels = canvas_pixels(page)
    box = page.locator("#view").bounding_box()
    for step in steps[:2]:
        heading = np.radians(step["yaw_deg"])
        sole_centre = np.add(step["position"], [0.065 * np.sin(heading), 0.0, 0.065 * np.cos(heading)])
        x, y = page.evaluate(f"window.stopyViewer.screenPoint({sole_centre.tolist()})")
        r, _, b = pixels[int(y - box["y"]) - 1 : int(y - box["y"]) + 2, int(x - box["x"]) - 1 : int(x - box["x"]) + 2].mean((0, 1))
        assert (b - r if step["foot"] == "left" else r - b) > 80, (step["foot"], r, b)
    # with walk on click off, a footstep laid on the ground drops the walk shown (it stayed over the longer path)
    page.uncheck("#auto-walk")
    x, y = page.evaluate("window.stopyViewer.screenPoint([2.4, 0.0, -0.1])")
    page.mouse.click(x, y)
    assert len(json.loads(page.input_value("#footsteps"))["footsteps"]) == len(wanted) + 1
    assert page.evaluate("window.stopyViewer.walk") is None and "Walk" in page.inner_text("#status")
    assert page.errors == []


def test_a_newer_pick_wins_a_refused_walk_shows_no_figure_and_says_why_in_view(page, server):
    # A course picked while another still loaded was replaced by the older one; a refused walk left the last
    # figure walking over the new footprints, with its message below the metrics, out of sight; Space on a
    # focused Walk button walked again instead of pausing.
    names = [c["name"] for c in httpx2.get(server + "/v1/courses").json()["courses"]]
    slow, quick = names[0], names[-1]

    held = []  # the slow course's request, answered once the quick one has walked (a handler that slept in it
    # held up the test's own thread, so under load the slow course could come back first)
    page.route(f"**/v1/courses/{slow}", held.append)
    n = int(page.evaluate("document.body.dataset.walkId"))
    page.select_option("#course", slow)
    page.select_option("#course", quick)
    wait_for_walk(page, n)
    deadline = time.monotonic() + 20
    while not held:
        assert time.monotonic() < deadline, "the slow course was never asked for"
        page.wait_for_timeout(50)
    held[0].continue_()
    page.wait_for_timeout(500)  # the slow course has come back by now
    quick_course = httpx2.get(server + f"/v1/courses/{quick}").json()
    assert len(json.loads(page.input_value("#footsteps"))["footsteps"]) == len(quick_course["footsteps"])
    assert page.evaluate("window.stopyViewer.walk.steps.length") == len(quick_course["footsteps"]) - 1

    n = int(page.evaluate("document.body.dataset.walkId"))
    page.click("#walk")  # focus on Walk: Space pauses, and walks nothing
    wait_for_walk(page, n)
    n = int(page.evaluate("document.body.dataset.walkId"))
    playing = page.evaluate("window.stopyViewer.playing")
    page.keyboard.press("Space")
    page.wait_for_timeout(300)
    assert page.evaluate("window.stopyViewer.playing") != playing and int(page.evaluate("document.body.dataset.walkId")) == n

    far = quick_course["footsteps"][:3] + [{"foot": quick_course["footsteps"][3]["foot"], "position": [0.0, 0.0, 40.0], "yaw_deg": 0.0}]
    page.fill("#footsteps", json.dumps({"footsteps": far}))
    page.click("#walk")
    page.wait_for_function(f"Number(document.body.dataset.walkId) > {n} && document.body.dataset.walkState === 'error'")
    assert page.evaluate("window.stopyViewer.walk") is None  # no figure over footprints it did not walk
    box, height = page.locator("#status").bounding_box(), page.viewport_size["height"]
    assert "impossible step" in page.inner_text("#status") and 0 <= box["y"] and box["y"] + box["height"] <= height, box
    n = int(page.evaluate("document.body.dataset.walkId"))
    page.fill("#footsteps", json.dumps({"footsteps": quick_course["footsteps"], "fps": 0}))  # (it walked at 60 fps)
    page.click("#walk")
    page.wait_for_function(f"Number(document.body.dataset.walkId) > {n} && document.body.dataset.walkState === 'error'")
    assert "fps" in page.inner_text("#status"), page.inner_text("#status")
    assert [e for e in page.errors if "422" not in e] == []


def test_an_unknown_library_in_the_address_says_so_and_walks_with_default(browser, server):
    context = browser.new_context(viewport={"width": 900, "height": 560})
    pg = context.new_page()
    pg.goto(server + "/?library=nope")
    pg.wait_for_function("document.querySelector('#status').textContent.includes('nope')", timeout=20_000)
    assert pg.inner_text("#status") == "no library named nope; walking with default"
    assert pg.input_value("#library") == "default"
    context.close()


def test_a_narrow_window_puts_the_view_over_the_panel_at_the_full_width(browser, server):
    context = browser.new_context(viewport={"width": 480, "height": 800})
    pg = context.new_page()
    pg.goto(server + "/?course=")
    pg.wait_for_function("document.querySelectorAll('#course option').length > 1", timeout=10_000)
    view = pg.evaluate("(() => { const r = document.getElementById('view').getBoundingClientRect();"
                       " return [r.left, r.top, r.width, r.height]; })()")
    panel = pg.evaluate("(() => { const r = document.getElementById('panel').getBoundingClientRect();"
                        " return [r.left, r.top, r.width, r.height]; })()")
    assert view[0] == 0 and view[2] == 480, view  # the view spans the window (it was 160 px beside the panel)
    assert 0.5 * 800 <= view[3] <= 0.6 * 800, view
    assert panel[0] == 0 and panel[2] == 480 and panel[1] >= view[1] + view[3] - 1, (panel, view)
    assert panel[1] + panel[3] <= 800 + 1, panel  # the panel scrolls within the window, under the view
    pg.locator("#walk").scroll_into_view_if_needed()
    assert pg.locator("#walk").is_visible()
    context.close()


def edit_while_held(pg, pattern: str, ask, course: dict) -> None:
    """`ask()` for something the page fetches at `pattern`, held back until the footsteps text is edited to
    `course`; then let through, and time given for its answer to come back."""
    held = []
    pg.route(pattern, held.append)
    ask()
    deadline = time.monotonic() + 20
    while not held:
        assert time.monotonic() < deadline, f"{pattern} was never asked for"
        pg.wait_for_timeout(50)
    pg.fill("#footsteps", json.dumps(course))
    pg.locator("#footsteps").dispatch_event("change")
    held[0].continue_()
    pg.wait_for_timeout(1000)  # the held answer has come back by now
    pg.unroute(pattern)


def test_an_edited_course_drops_the_walk_and_a_pasted_courses_keys_are_the_servers_to_judge(page, server):
    # Edited footprints were redrawn while the old walk went on over bare ground; a course the page itself refused
    # left the last walk's metrics looking current; unknown keys walked as if they were not there, and a pasted
    # foot_locking was overridden by the checkbox unsaid.
    course = shortest_course(server)
    steps = httpx2.get(server + f"/v1/courses/{course['name']}").json()["footsteps"]
    n = int(page.evaluate("document.body.dataset.walkId"))
    page.fill("#footsteps", json.dumps({"footsteps": steps}))
    page.click("#walk")
    wait_for_walk(page, n)
    moved = [{**s, "position": [s["position"][0] + 1.5, s["position"][1], s["position"][2]]} for s in steps]
    page.fill("#footsteps", json.dumps({"footsteps": moved}))
    page.locator("#footsteps").dispatch_event("change")
    assert page.evaluate("window.stopyViewer.walk") is None
    assert "stale" in page.get_attribute("#metrics", "class") and "Walk" in page.inner_text("#status")

    n = int(page.evaluate("document.body.dataset.walkId"))
    page.click("#walk")
    wait_for_walk(page, n)
    assert "stale" not in (page.get_attribute("#metrics", "class") or "")
    n = int(page.evaluate("document.body.dataset.walkId"))
    page.fill("#footsteps", "{not json")
    page.click("#walk")
    page.wait_for_function(f"Number(document.body.dataset.walkId) > {n}")
    assert "stale" in page.get_attribute("#metrics", "class")

    n = int(page.evaluate("document.body.dataset.walkId"))
    page.fill("#footsteps", json.dumps({"footsteps": steps, "speed": 2}))
    page.click("#walk")
    page.wait_for_function(f"Number(document.body.dataset.walkId) > {n} && document.body.dataset.walkState === 'error'")
    assert "speed" in page.inner_text("#status"), page.inner_text("#status")

    assert page.is_checked("#foot-locking")
    n = int(page.evaluate("document.body.dataset.walkId"))
    page.fill("#footsteps", json.dumps({"footsteps": steps, "foot_locking": False}))
    page.click("#walk")
    wait_for_walk(page, n)
    assert not page.is_checked("#foot-locking") and "foot_locking" not in page.input_value("#footsteps")
    assert page.evaluate("window.stopyViewer.walk.metrics.foot_locking") is False
    # one that is no true or false is the service's to refuse, and a format the page does not show is refused
    for extra, says in (({"foot_locking": "no"}, "foot_locking"), ({"format": "bvh"}, "format")):
        n = int(page.evaluate("document.body.dataset.walkId"))
        page.fill("#footsteps", json.dumps({"footsteps": steps, **extra}))
        page.click("#walk")
        page.wait_for_function(f"Number(document.body.dataset.walkId) > {n} && document.body.dataset.walkState === 'error'")
        assert says in page.inner_text("#status"), page.inner_text("#status")
    # an edit while a walk is still on its way: that walk is not shown over the edited footprints when it comes
    page.fill("#footsteps", json.dumps({"footsteps": steps}))
    edit_while_held(page, "**/v1/libraries/*/walk", lambda: page.click("#walk"), {"footsteps": moved})
    assert page.evaluate("window.stopyViewer.walk") is None and page.evaluate("document.body.dataset.walkState") != "ready"
    # an edit while a course is still on its way is kept (the course came and took its place)
    edit_while_held(page, f"**/v1/courses/{course['name']}", lambda: page.select_option("#course", course["name"]),
                    {"footsteps": moved})
    assert json.loads(page.input_value("#footsteps"))["footsteps"] == moved
    assert [e for e in page.errors if "422" not in e] == []
