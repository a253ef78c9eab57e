"""The live view in a real browser: headless Chromium renders it, we read the screenshot's pixels.

Marked ``browser``. Chromium is required (Debian package ``chromium``; CI installs it): when it
is missing this test FAILS, it does not skip. It takes a few seconds: one Chromium start, screenshots until the picture settles.

The test records the camera the browser actually used (viser reports it to the server), projects
the arm's links and the scene's obstacles into the screenshot with it, and checks that the arm's
colour is drawn where the links are, the obstacles' colour where the obstacles are, and neither
where the scene is empty.
"""

from __future__ import annotations

import base64
import colorsys
import io
import json
import os
import shutil
import signal
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from armtwin.twin import load_scene
from armtwin.urdf import load_robot

pytestmark = pytest.mark.browser

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
    "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars",
]
WIDTH, HEIGHT = 800, 600


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("headless Chromium is needed for the browser test: apt-get install -y chromium")


def devtools_page(proc, profile, deadline: float) -> str:
    """The DevTools WebSocket URL of the first page of Chromium ``proc`` (started with
    ``--user-data-dir=profile --remote-debugging-port=0``), waited for until ``deadline``."""
    port_file = Path(profile) / "DevToolsActivePort"
    while not (port_file.is_file() and port_file.read_text().strip()):
        assert proc.poll() is None, f"chromium exited with status {proc.returncode}"
        assert time.monotonic() < deadline, "chromium did not open its DevTools port"
        time.sleep(0.05)
    port = port_file.read_text().split()[0]
    pages = []
    while not pages:
        assert time.monotonic() < deadline, "chromium opened no page"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
            pages = [t for t in json.load(r) if t.get("type") == "page"]
        time.sleep(0.05)
    return pages[0]["webSocketDebuggerUrl"]


def screenshot(url: str, profile, timeout: float = 90.0, ready=lambda: True) -> np.ndarray:
    """Open ``url`` in headless Chromium and screenshot it once the picture stops changing.

    ``ready()`` must also hold before a picture counts as settled (the test waits for the
    viewer's camera to report the final canvas size: the first camera update can come before
    the device-metrics override has resized the page).

    Chromium is driven over its DevTools protocol (``Page.captureScreenshot``) rather than
    ``--screenshot``: software WebGL can need seconds for its first frames on a busy machine,
    and polling until two screenshots agree waits exactly as long as needed.
    """
    from PIL import Image
    from websockets.sync.client import connect

    proc = subprocess.Popen(
        [chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={WIDTH},{HEIGHT}",
         "--remote-debugging-port=0", url],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + timeout
    try:
        previous, shots = None, 0
        with connect(devtools_page(proc, profile, deadline), max_size=None, open_timeout=10) as ws:
            ws.send(json.dumps({"id": 0, "method": "Emulation.setDeviceMetricsOverride", "params": {
                "width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False}}))
            while True:
                assert time.monotonic() < deadline, f"the page did not settle within {timeout} s"
                shots += 1
                ws.send(json.dumps({"id": shots, "method": "Page.captureScreenshot", "params": {"format": "png"}}))
                while (reply := json.loads(ws.recv(timeout=30))).get("id") != shots:
                    pass
                png = base64.b64decode(reply["result"]["data"])
                if png == previous and shots > 2 and ready():
                    break
                previous = png
                time.sleep(0.4)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def project(points, cam) -> np.ndarray:
    """Pixel (u, v) of world points for a viser camera (OpenCV frame: x right, y down, z forward)."""
    from viser import transforms as vtf

    position, wxyz, fov, width, height = cam
    R = vtf.SO3(np.asarray(wxyz)).as_matrix()
    p_cam = (np.asarray(points, dtype=float) - position) @ R  # R^T (p - t), row-wise
    assert np.all(p_cam[:, 2] > 0), "a point is behind the camera"
    f = (height / 2.0) / np.tan(fov / 2.0)  # fov is vertical
    return np.stack([f * p_cam[:, 0] / p_cam[:, 2] + width / 2.0,
                     f * p_cam[:, 1] / p_cam[:, 2] + height / 2.0], axis=1)


def patch(img, uv, r=4) -> np.ndarray:
    u, v = int(round(uv[0])), int(round(uv[1]))
    assert 0 <= u < img.shape[1] and 0 <= v < img.shape[0], f"pixel {u, v} outside the screenshot"
    return img[max(v - r, 0): v + r + 1, max(u - r, 0): u + r + 1].reshape(-1, 3)


def is_arm_orange(rgb) -> np.ndarray:
    """The URDF's link colour (216, 114, 25) under any shading: hue about 28 degrees, saturated."""
    hsv = np.array([colorsys.rgb_to_hsv(*(c / 255.0)) for c in rgb])
    return (hsv[:, 0] * 360 > 14) & (hsv[:, 0] * 360 < 40) & (hsv[:, 1] > 0.5) & (hsv[:, 2] > 0.2)


def is_obstacle_green(rgb) -> np.ndarray:
    rgb = rgb.astype(int)
    return (rgb[:, 1] > rgb[:, 0] + 12) & (rgb[:, 1] > rgb[:, 2] + 12)


def ray_clearance(eye, points, centre) -> np.ndarray:
    """Distance of ``centre`` from each segment eye -> point."""
    d = points - eye
    t = np.clip(((centre - eye) @ d.T) / np.sum(d * d, axis=1), 0.0, 1.0)
    return np.linalg.norm(eye + t[:, None] * d - centre, axis=1)


def bounding_radius(ob) -> float:
    """Radius of a sphere about ``ob.position`` that holds the obstacle (box, sphere or cylinder)."""
    if ob.shape == "sphere" and ob.radius is not None:
        return ob.radius
    if ob.shape == "box" and ob.size is not None:
        return 0.5 * float(np.linalg.norm(ob.size))
    if ob.shape == "cylinder" and ob.radius is not None and ob.length is not None:
        return float(np.hypot(ob.radius, 0.5 * ob.length))
    raise AssertionError(f"obstacle {ob.name!r}: no bounding sphere for a {ob.shape}")


def segment(a, b, n=7) -> np.ndarray:
    t = np.linspace(0.15, 0.85, n)[:, None]
    return a + t * (b - a)


def test_browser_draws_the_arm_and_obstacles_where_the_twin_has_them(make_twin, tmp_path):
    from armtwin.view import TwinView

    ps = load_robot("hebi-rrr")
    scene = load_scene("default", "rrr")
    q = np.array([0.9, 0.7, -0.9])
    cameras = []
    got_camera = threading.Event()
    with TwinView(ps, scene, twin=make_twin(ps, scene), announce=False) as view:
        @view.server.on_client_connect
        def _(client):
            @client.camera.on_update
            def _(cam):
                cameras.append((cam.position.copy(), cam.wxyz.copy(), cam.fov, cam.image_width, cam.image_height))
                got_camera.set()

        view.set_q(q)
        frame = view.flush()
        assert not frame.collision
        img = screenshot(view.url, tmp_path,
                         ready=lambda: bool(cameras) and (cameras[-1][3], cameras[-1][4]) == (WIDTH, HEIGHT))
        assert got_camera.is_set(), "the browser never reported its camera: did it connect?"
    cam = cameras[-1]
    assert img.shape[:2] == (HEIGHT, WIDTH) == (cam[4], cam[3])  # the camera saw the screenshot's canvas

    L = ps.lengths
    p = ps.p
    shoulder = ps.family.fk(q, p * [1, 0, 0, 1])  # FK with l2 = l3 = 0: the shoulder joint
    elbow = ps.family.fk(q, p * [1, 1, 0, 1])  # l3 = 0: the elbow joint
    wrist = ps.family.fk(q, np.array([L["l1"], L["l2"], L["l3"] - 0.05, L["o1"]]))  # before the gripper
    arm = np.vstack([segment(shoulder, elbow), segment(elbow, wrist)])
    # the same points turned 180 degrees about z, where nothing is, keeping those with no obstacle
    # between them and the camera (bounding spheres, with a margin)
    empty = arm * [-1, -1, 1]
    clear = np.ones(len(empty), dtype=bool)
    for ob in scene.obstacles:
        clear &= ray_clearance(cam[0], empty, np.asarray(ob.position)) > bounding_radius(ob) + 0.02
    empty = empty[clear]
    assert len(empty) >= 8

    arm_hits = np.array([is_arm_orange(patch(img, uv)).any() for uv in project(arm, cam)])
    empty_hits = np.array([is_arm_orange(patch(img, uv, r=6)).any() for uv in project(empty, cam)])
    assert arm_hits.mean() >= 0.8, f"arm colour found at only {arm_hits.sum()} of {len(arm)} link points"
    assert not empty_hits.any(), "arm colour drawn where the scene is empty"
    # the empty places show the background, the arm's places do not
    bg = np.array([patch(img, uv).mean(axis=0) for uv in project(empty, cam)])
    fg = np.array([patch(img, uv).mean(axis=0) for uv in project(arm, cam)])
    assert np.median(np.abs(fg - np.median(bg, axis=0)).sum(axis=1)) > 60

    centres = np.array([ob.position for ob in scene.obstacles])
    green = np.array([is_obstacle_green(patch(img, uv)).mean() for uv in project(centres, cam)])
    assert np.all(green > 0.5), f"obstacle colour missing at {[o.name for o, g in zip(scene.obstacles, green) if g <= 0.5]}"
    assert not any(is_obstacle_green(patch(img, uv, r=6)).any() for uv in project(empty, cam))
