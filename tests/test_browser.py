"""The meshcat page as a person sees it: opened in headless Chromium (software GL), screenshot compared with
an empty meshcat page; no console errors; no network requests (every host name is unresolvable here, so any
request would log an error).

Needs Debian's ``chromium`` (``.ci/run`` installs it when missing); skipped without it.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from sctqp.cli import app
from sctqp.demos import load_example_demonstrations
from sctqp.skills import Skill, save_skill
from sctqp.viz import SkillScene

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")

WIDTH, HEIGHT = 1280, 800
_CONSOLE_ERROR = re.compile(r":ERROR:CONSOLE|Uncaught|net::ERR_|Failed to load resource")


def _open(page: Path | str, folder: Path) -> tuple[np.ndarray, list[str]]:
    """Screenshot (HEIGHT, WIDTH, 3) uint8 of ``page`` (a file, or a local http URL) and the browser log
    lines that report page errors."""
    from PIL import Image

    local = isinstance(page, str)
    stem = "live" if local else page.stem
    screenshot = folder / f"{stem}.png"
    done = subprocess.run(
        [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--no-first-run",
            f"--user-data-dir={folder / ('profile_' + stem)}",
            "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader",
            f"--window-size={WIDTH},{HEIGHT}",
            "--virtual-time-budget=15000",
            # every host unresolvable (a request would log an error); the live view's own 127.0.0.1 excepted
            "--host-resolver-rules=MAP * ~NOTFOUND" + (", EXCLUDE 127.0.0.1" if local else ""),
            "--enable-logging=stderr",
            "--v=0",
            f"--screenshot={screenshot}",
            page if local else page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert done.returncode == 0 and screenshot.is_file(), done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if _CONSOLE_ERROR.search(line)]
    image = np.asarray(Image.open(screenshot).convert("RGB"))
    assert image.shape == (HEIGHT, WIDTH, 3)
    return image, errors


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[np.ndarray, list[str], Path]]:
    """The empty meshcat page, the page of ``sctqp view`` on a skill file, and a page with a script error."""
    folder = tmp_path_factory.mktemp("browser")
    skill = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), name="approach")
    source = save_skill(skill, folder / "approach.npz")
    view = folder / "view.html"
    result = CliRunner().invoke(app, ["view", str(source), "-o", str(view)])
    assert result.exit_code == 0, result.output
    empty = SkillScene().save_html(folder / "empty.html")
    broken = folder / "broken.html"
    broken.write_text(empty.read_text().replace("</body>", "<script>no_such_function();</script></body>"))
    out = {}
    for name, page in (("empty", empty), ("view", view), ("broken", broken)):
        image, errors = _open(page, folder)
        out[name] = (image, errors, page)
    return out


@pytest.mark.slow
def test_the_page_shows_the_robot_and_the_tube_framed_to_fill_the_view(pages) -> None:
    empty, _, _ = pages["empty"]
    view, _, _ = pages["view"]
    changed = np.abs(view.astype(int) - empty.astype(int)).max(axis=2) > 40
    assert changed.mean() > 0.25, (
        changed.mean()
    )  # robot, table, bottle and tube: well over 10 % of the pixels
    # the robot (light grey, unsaturated) and the tube (blue, translucent) are each large in the picture
    rgb = view.astype(int)
    robot = changed & (rgb.min(axis=2) > 170) & (np.ptp(rgb, axis=2) < 30)
    tube = changed & (rgb[..., 2] > rgb[..., 0] + 60) & (rgb[..., 2] > rgb[..., 1] + 20)
    bottle = changed & (rgb[..., 1] > rgb[..., 0] + 50) & (rgb[..., 1] > rgb[..., 2] + 30)
    for name, mask, share, extent in (
        ("robot", robot, 0.03, 0.5),
        ("tube", tube, 0.01, 0.25),
        ("bottle", bottle, 0.005, 0.1),
    ):
        ys, _ = np.nonzero(mask)
        assert mask.mean() > share, (name, mask.mean())
        assert np.ptp(ys) > extent * HEIGHT, (name, np.ptp(ys))  # tall in the view, not a speck far away


def test_the_page_logs_no_console_error_and_makes_no_network_request(pages) -> None:
    _, errors, page = pages["view"]
    assert errors == []
    html = page.read_text()
    urls = re.findall(r"https?://[^\s\"'<>)]+", html)
    assert set(urls) <= {"http://www.w3.org/1999/xhtml"}, set(urls)  # an XML namespace name, never fetched
    assert not re.search(r"<(?:script|link|img)[^>]+(?:src|href)=", html)  # nothing loaded from elsewhere
    assert ".connect(" not in html.split("</script>")[-2]  # the page's own script opens no websocket


def test_the_console_check_sees_a_script_error(pages) -> None:
    _, errors, _ = pages["broken"]
    assert any("no_such_function" in line for line in errors), errors


def test_the_live_teleoperation_view_shows_the_robot_tube_and_state_board(pages, tmp_path: Path) -> None:
    # issue 9 item 4: the live view (sctqp teleop's meshcat server on 127.0.0.1) as a person sees it
    import time

    from sctqp.teleop.keyboard import Intent
    from sctqp.teleop.live_view import LiveView
    from sctqp.teleop.session import BUNDLED, TeleopSession, load_source

    session = TeleopSession(load_source(BUNDLED))
    view = LiveView(session)
    try:
        assert view.url.startswith("http://127.0.0.1:")
        for _ in range(50):
            session.tick(Intent(np.array([0.0, 0.0, 1.0])))
            view.update(session.snapshot())
            time.sleep(0.01)
        deadline = time.monotonic() + 30.0
        while view.frames_sent < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert view.frames_sent >= 3 and view.error == ""
        empty, _, _ = pages["empty"]
        # the live page fills in from the server's websocket in real time, which chromium's virtual time
        # budget does not wait for: on a loaded machine the first screenshot can come before the scene, so
        # up to three screenshots (each a fresh browser), the first with everything in it counts
        for attempt in range(3):
            folder = tmp_path / f"attempt_{attempt}"
            folder.mkdir()
            image, errors = _open(view.url, folder)
            changed = np.abs(image.astype(int) - empty.astype(int)).max(axis=2) > 40
            rgb = image.astype(int)
            robot = changed & (rgb.min(axis=2) > 170) & (np.ptp(rgb, axis=2) < 30)  # robot and white board
            tube = changed & (rgb[..., 2] > rgb[..., 0] + 60) & (rgb[..., 2] > rgb[..., 1] + 20)
            if changed.mean() > 0.10 and robot.mean() > 0.02 and tube.mean() > 0.002:
                break
    finally:
        view.close()
    assert changed.mean() > 0.10, changed.mean()
    assert robot.mean() > 0.02 and tube.mean() > 0.002, (robot.mean(), tube.mean())
    assert errors == [], errors


def _screenshots_after(url: str, delays: list[float], folder: Path) -> list[np.ndarray]:
    """Open ``url`` in headless Chromium now and screenshot it ``delays`` s after opening (DevTools protocol:
    the live page's websocket is not governed by --virtual-time-budget); (HEIGHT, WIDTH, 3) uint8 each."""
    import asyncio
    import base64
    import io
    import json
    import time
    import urllib.request

    from PIL import Image
    from tornado.websocket import websocket_connect

    profile = folder / "profile_devtools"
    browser = subprocess.Popen(
        [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader",
            f"--window-size={WIDTH},{HEIGHT}",
            "--remote-debugging-port=0",
            f"--user-data-dir={profile}",
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30.0
        while not (port_file.is_file() and port_file.read_text().strip()):
            assert time.monotonic() < deadline, "chromium did not open its DevTools port"
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=10) as answer:
            page = next(t["webSocketDebuggerUrl"] for t in json.load(answer) if t["type"] == "page")

        async def run() -> list[bytes]:
            connection = await websocket_connect(page, max_message_size=1 << 28)
            ids = iter(range(1, 10_000))

            async def call(method: str, params: dict | None = None) -> dict:
                ident = next(ids)
                await connection.write_message(
                    json.dumps({"id": ident, "method": method, "params": params or {}})
                )
                while True:
                    reply = json.loads(await connection.read_message())
                    if reply.get("id") == ident:
                        return reply.get("result", {})

            size = {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False}
            await call("Emulation.setDeviceMetricsOverride", size)
            await call("Page.navigate", {"url": url})
            opened = time.monotonic()
            shots = []
            for delay in delays:
                await asyncio.sleep(max(0.0, opened + delay - time.monotonic()))
                shots.append(
                    base64.b64decode((await call("Page.captureScreenshot", {"format": "png"}))["data"])
                )
            connection.close()
            return shots

        pngs = asyncio.run(asyncio.wait_for(run(), 120.0))
    finally:
        browser.kill()
        browser.wait(timeout=10)
    images = [np.asarray(Image.open(io.BytesIO(png)).convert("RGB")) for png in pngs]
    for i, image in enumerate(images):
        Image.fromarray(image).save(folder / f"live_after_{delays[i]:g}s.png")
    return images


@pytest.mark.slow
def test_the_live_page_opened_as_its_url_is_printed_is_framed_on_the_arm_and_tube(
    pages, tmp_path: Path
) -> None:
    # issue 18 item 7: a person opens the page as soon as `sctqp teleop` prints it; the first view must be
    # the arm, the tube and the bottle large in the frame, not meshcat's default camera on a small robot
    import os
    import sys
    import time

    from sctqp.teleop.session import BUNDLED, load_source

    skill = save_skill(load_source(BUNDLED), tmp_path / "approach.npz")
    session = subprocess.Popen(
        [sys.executable, "-m", "sctqp.cli", "teleop", str(skill), "--input", "none", "--duration", "60"],
        cwd=Path(__file__).resolve().parents[1],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    try:
        url = None
        deadline = time.monotonic() + 120.0
        assert session.stdout is not None
        while url is None and time.monotonic() < deadline:  # readline: the session prints lines until then
            line = session.stdout.readline()
            assert line, "sctqp teleop ended before printing its live view's URL"
            found = re.search(r"live view: (http://127\.0\.0\.1:\d+/static/)", line)
            url = found.group(1) if found else None
        assert url is not None
        printed = time.monotonic()
        first, later = _screenshots_after(url, [1.0, 4.0], tmp_path)
        assert time.monotonic() - printed < 2.0 + 4.0 + 30.0  # opened within ~2 s (chromium's start)
    finally:
        session.terminate()
        try:
            session.wait(timeout=20)
        except subprocess.TimeoutExpired:
            session.kill()
            session.wait(timeout=10)
    empty, _, _ = pages["empty"]
    for image in (first, later):
        changed = np.abs(image.astype(int) - empty.astype(int)).max(axis=2) > 40
        rgb = image.astype(int)
        robot = (
            changed & (rgb.min(axis=2) > 170) & (np.ptp(rgb, axis=2) < 30)
        )  # the arm (and the white board)
        tube = changed & (rgb[..., 2] > rgb[..., 0] + 60) & (rgb[..., 2] > rgb[..., 1] + 20)
        bottle = changed & (rgb[..., 1] > rgb[..., 0] + 50) & (rgb[..., 1] > rgb[..., 2] + 30)
        for name, mask, share, extent in (
            ("robot", robot, 0.01, 0.25),  # meshcat's default camera: 0.05 % of the pixels, 8 % of the height
            ("tube", tube, 0.005, 0.25),
            ("bottle", bottle, 0.001, 0.15),
        ):
            ys, _ = np.nonzero(mask)
            assert mask.mean() > share, (name, mask.mean())
            assert np.ptp(ys) > extent * HEIGHT, (name, np.ptp(ys))  # large in the view, not a speck
