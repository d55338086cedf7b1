"""A recording as a user sees it: rerun's web viewer in headless Chromium, screenshot, and the
arm views are not empty (the arm's colour is on screen in the right-hand panels)."""

import asyncio
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _screenshot(url, out, wait_s, tmp, ready=None):
    """A PNG of ``url`` after ``wait_s``; with ``ready`` (PNG bytes -> bool), the first screenshot
    it accepts, polled every 2 s up to ``wait_s`` (the last one if none is)."""
    import websockets

    port = _free_port()
    chrome = subprocess.Popen(
        [shutil.which("chromium"), "--headless=new", "--no-sandbox", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp / 'chromium'}", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
         f"--remote-debugging-port={port}", "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    try:
        for _ in range(100):
            try:
                tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json"))
                break
            except OSError:
                time.sleep(0.2)
        ws_url = next(t for t in tabs if t["type"] == "page")["webSocketDebuggerUrl"]

        async def run():
            async with websockets.connect(ws_url, max_size=100_000_000) as ws:
                counter = [0]

                async def call(method, **params):
                    counter[0] += 1
                    await ws.send(json.dumps({"id": counter[0], "method": method, "params": params}))
                    while True:
                        msg = json.loads(await ws.recv())
                        if msg.get("id") == counter[0]:
                            return msg

                await call("Emulation.setDeviceMetricsOverride", width=1600, height=1000, deviceScaleFactor=1,
                           mobile=False)
                await call("Page.navigate", url=url)
                waited, step = 0.0, (2.0 if ready else wait_s)
                while True:
                    await asyncio.sleep(step)
                    waited += step
                    shot = await call("Page.captureScreenshot", format="png")
                    data = base64.b64decode(shot["result"]["data"])
                    if ready is None or ready(data) or waited >= wait_s:
                        out.write_bytes(data)
                        return

        asyncio.run(run())
    finally:
        os.killpg(chrome.pid, signal.SIGKILL)
        chrome.wait()


def _rgb(png_bytes):
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png_bytes)).convert("RGB")).astype(int)


def _both_arm_views_drawn(img, colour):
    """The arm's colour in both right-hand panels (true scale on top, magnified below)."""
    h, w, _ = img.shape
    right = np.all(np.abs(img - np.array(colour)) < 40, axis=-1)[:, w // 2:]
    return right[: h // 2].sum() > 100 and right[h // 2:].sum() > 100


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed (.ci/run installs it)")
def test_demo_recording_shows_the_arm_in_the_web_viewer(tmp_path):
    from PIL import Image

    from flexsim.io.controller_files import load_controller
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.io.record import COLORS, record_run
    from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, _ = load_controller(ROOT / "controllers" / "recommended.npz")
    r = run_closed_loop(spec, MujocoArm.from_spec(spec), K, Reference((0.5, 1.0), (0.9, 1.4)), RunOptions(duration_s=1.2))
    rrd = record_run(r, tmp_path / "demo.rrd")
    web, grpc = _free_port(), _free_port()
    # `python -m rerun` starts the viewer binary as a child: its own process group, killed whole.
    viewer = subprocess.Popen([sys.executable, "-m", "rerun", str(rrd), "--serve-web", "--web-viewer-port", str(web),
                               "--port", str(grpc)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        time.sleep(3)
        png = tmp_path / "shot.png"
        _screenshot(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{grpc}%2Fproxy", png, 40, tmp_path,
                    ready=lambda data: _both_arm_views_drawn(_rgb(data), COLORS["mujoco"]))
    finally:
        os.killpg(viewer.pid, signal.SIGKILL)
        viewer.wait()
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    h, w, _ = img.shape
    blue = np.all(np.abs(img - np.array(COLORS["mujoco"])) < 40, axis=-1)
    right = blue[:, w // 2:]
    top, bottom = right[: h // 2], right[h // 2:]
    # Both arm views (true scale, magnified) hold the MuJoCo arm, drawn in its colour.
    assert top.sum() > 100 and bottom.sum() > 100, (top.sum(), bottom.sum())
