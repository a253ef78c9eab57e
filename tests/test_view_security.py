"""The live view against other web pages: only the view's own page may open its WebSocket
(issue 26 item 3), and user text is shown as text, never run as markup (issue 27 item 2).

The WebSocket tests speak to a real view's server with the ``websockets`` client (the header a
browser sends is ``Origin``); the escaping test drives headless Chromium (marked ``browser``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from armtwin.twin import load_scene, parse_scene
from armtwin.urdf import load_robot
from armtwin.view import TwinView
from armtwin.view.guard import OriginGuard
from armtwin.view.text import md_text, plain_text

ROOT = Path(__file__).resolve().parent.parent
HOSTILE = ('<img src=x onerror="document.title=`pwned-img`"><iframe srcdoc="<script>parent.document.title='
           '`pwned`</script>"></iframe> **bold** ![pic](http://127.0.0.1:1/armtwin-xss.png) '
           '[link](javascript:armtwinXss) www.armtwin-xss.example {alert(1)}')


def _connect(url: str, origin: str | None, host: str | None = None):
    """Open the view's WebSocket as a page from ``origin`` would (``host``: the host and port in
    the URL, the socket still goes to the view): the first message, or the HTTP status that
    refused it."""
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    from websockets.typing import Origin, Subprotocol

    port = int(url.rsplit(":", 1)[1])
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    try:
        with connect(f"ws://{host or f'127.0.0.1:{port}'}", sock=sock, origin=None if origin is None else Origin(origin),
                     subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], open_timeout=10) as ws:
            return ws.recv(timeout=10)
    except InvalidStatus as exc:
        return exc.response.status_code


@pytest.fixture(scope="module")
def view():
    ps = load_robot("hebi-rrr")
    with TwinView(ps, load_scene("default", "rrr"), announce=False) as v:
        yield v


def test_a_websocket_from_a_foreign_origin_is_refused(view, capsys):
    port = view.port
    assert _connect(view.url, "http://evil.example") == 403
    assert _connect(view.url, f"http://127.0.0.1:{port + 1}") == 403      # another port is another page
    assert _connect(view.url, None) == 403                                # no Origin: not a page of ours
    assert _connect(view.url, "null") == 403                              # a sandboxed or file:// page
    # DNS rebinding: the attacker's name resolves to this machine; Origin and Host agree, the name does not
    assert _connect(view.url, f"http://evil.example:{port}", host=f"evil.example:{port}") == 403
    assert "the view refused a WebSocket from 'http://evil.example'" in capsys.readouterr().err


def test_the_views_own_page_connects_by_any_of_its_addresses(view):
    port = view.port
    for origin, host in ((view.url, None), (f"http://localhost:{port}", f"localhost:{port}"),
                         (f"http://127.0.0.1:{port}", None)):
        first = _connect(view.url, origin, host)
        assert isinstance(first, bytes) and len(first) > 100, f"{origin} was refused: {first}"
    # an SSH tunnel's local port: the page and its WebSocket share that address
    assert isinstance(_connect(view.url, "http://127.0.0.1:18080", host="127.0.0.1:18080"), bytes)


def test_plain_http_is_served_by_its_own_names_only(view):
    with urllib.request.urlopen(view.url, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read().lower()
    req = urllib.request.Request(view.url, headers={"Host": f"evil.example:{view.port}"})
    with pytest.raises(urllib.error.HTTPError, match="403"):
        urllib.request.urlopen(req, timeout=10)


@pytest.mark.parametrize("headers,refused", [
    ({"Host": "127.0.0.1:8080", "Upgrade": "websocket", "Origin": "http://127.0.0.1:8080"}, False),
    ({"Host": "[::1]:8080", "Upgrade": "websocket", "Origin": "http://[::1]:8080"}, False),
    ({"Host": "localhost", "Upgrade": "websocket", "Origin": "http://localhost:80"}, False),
    ({"Host": "view.localhost:9", "Upgrade": "WebSocket", "Origin": "http://view.localhost:9"}, False),
    ({"Host": "10.1.2.3:8080", "Upgrade": "websocket", "Origin": "https://10.1.2.3:8080"}, False),  # a TLS proxy
    ({"Host": "10.1.2.3:8080", "Upgrade": "websocket", "Origin": "https://10.1.2.3"}, True),        # port 443
    ({"Host": "127.0.0.1:8080", "Upgrade": "websocket", "Origin": "http://127.0.0.1"}, True),
    ({"Host": "127.0.0.1:8080", "Upgrade": "websocket", "Origin": "ftp://127.0.0.1:8080"}, True),
    ({"Host": "127.0.0.1:8080", "Upgrade": "websocket", "Origin": "http://127.0.0.1:8080.evil.example"}, True),
    ({"Host": "attacker.example:8080", "Upgrade": "websocket", "Origin": "http://attacker.example:8080"}, True),
    ({"Host": "127.0.0.1:8080@evil", "Upgrade": "websocket", "Origin": "http://127.0.0.1:8080"}, True),
    ({"Upgrade": "websocket", "Origin": "http://127.0.0.1:8080"}, True),
    ({"Host": "127.0.0.1:8080"}, False),                               # the page itself, its scripts
    ({"Host": "robot-pc.lab:8080", "Upgrade": "websocket", "Origin": "http://robot-pc.lab:8080"}, True),
])
def test_the_origin_rule(headers, refused):
    assert (OriginGuard("127.0.0.1").refusal(headers) is not None) is refused
    # the name the view was told to listen on is one of its names
    named = {**headers, "Host": "robot-pc.lab:8080"} if "Host" in headers else headers
    if headers.get("Origin", "").endswith("robot-pc.lab:8080"):
        assert OriginGuard("robot-pc.lab").refusal(named) is None


def test_only_the_guard_starts_a_viser_server():
    """Every command that serves the view (view, run/pick-place --view, mirror/execute --view,
    demo --view) goes through TwinView, and TwinView through the guard."""
    starts = []
    for path in sorted((ROOT / "armtwin").rglob("*.py")) + sorted((ROOT / "bridge").rglob("*.py")):
        text = path.read_text()
        if "ViserServer(" in text:
            starts.append(path.relative_to(ROOT).as_posix())
    assert starts == ["armtwin/view/guard.py"]
    live = (ROOT / "armtwin" / "view" / "live.py").read_text()
    assert "start_viser(viser, host, int(port))" in live


@pytest.mark.parametrize("command", [
    ["view", "hebi-rrr", "--duration", "6"],
    ["mirror", "makeblock-rrp", "--backend", "sim", "--view", "--duration", "6"],
])
def test_commands_that_serve_the_view_refuse_foreign_pages(command):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "armtwin", *command], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        assert proc.stderr is not None
        url, seen = None, []
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            m = re.search(r"live view at (http://127\.0\.0\.1:\d+)", line)
            url = m.group(1) if m else None
        assert url, f"no view URL printed: {''.join(seen)}"
        assert _connect(url, "http://evil.example") == 403
        assert isinstance(_connect(url, url), bytes)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


# ---------------------------------------------------------------------- user text
def test_markdown_text_shows_every_character_literally():
    assert md_text("link3") == "link3"
    assert md_text("<b>x</b>") == "\\<b\\>x\\<\\/b\\>"
    assert md_text("www.a:b@c") == "www\u2060\\.a\u2060\\:b\u2060\\@c"
    assert md_text("a\nb\x1b[2J\u2028") == "a\\\\x0ab\\\\x1b\\[2J\\\\u2028"
    assert "\n" not in md_text("x\r\ny") and "\n" not in plain_text("x\ny")
    assert plain_text("ball ±5 mm") == "ball ±5 mm"
    assert plain_text("abc\u202edef") == "abc\\u202edef"              # a bidi override, shown


def test_the_read_out_carries_a_hostile_name_escaped(make_twin):
    ps = load_robot("hebi-rrr")
    scene = _hostile_scene(ps)
    with TwinView(ps, scene, twin=make_twin(ps, scene), announce=False) as v:
        v.set_status(HOSTILE)
        frame = v.flush()
        assert frame.collision and any(HOSTILE in pair for pair in frame.contacts)
        readout = v._readout_md.content           # what viser sends the browser
        assert md_text(HOSTILE) in readout and md_text(HOSTILE) in v._status_md.content
        for content in (readout, v._status_md.content):     # no markup character left unescaped
            assert re.search(r"(?<!\\)[<>!\[\]{}*`]", content.replace("**", "")) is None


def _hostile_scene(ps):
    tcp = ps.tcp(ps.home)
    return parse_scene(f"name = 'hostile'\n[[obstacle]]\nname = '{HOSTILE}'\nshape = 'sphere'\nradius = 0.03\n"
                       f"position = {tcp.tolist()}\n")


@pytest.mark.browser
@pytest.mark.slow
def test_the_browser_shows_a_hostile_obstacle_name_as_text(make_twin, tmp_path):
    """At a colliding pose the read-out names an obstacle called ``<iframe srcdoc=<script>...>``
    (and an ``<img onerror>``, a Markdown image and link): in headless Chromium none of them
    becomes an element, no script runs, and the page shows the name's characters."""
    ps = load_robot("hebi-rrr")
    scene = _hostile_scene(ps)
    with TwinView(ps, scene, twin=make_twin(ps, scene), announce=False) as v:
        v.add_point(HOSTILE.replace("/", "|"), ps.tcp(ps.home), 0.01)
        v.set_status(HOSTILE)
        assert v.flush().collision
        probe = ("JSON.stringify({title: document.title, text: document.body.innerText, "
                 "planted: [...document.querySelectorAll('*')].filter(e => [...e.attributes].some("
                 "a => /armtwin|pwned|srcdoc|onerror/i.test(a.name + a.value))).map(e => e.outerHTML.slice(0, 300)), "
                 "frames: document.querySelectorAll('iframe').length})")
        page = evaluate_when(v.url, tmp_path, probe, lambda r: "COLLISION" in r["text"] and "status" in r["text"])
    assert page["title"] not in ("pwned", "pwned-img")
    assert page["planted"] == [] and page["frames"] == 0, page["planted"]
    text = " ".join(page["text"].replace("\u2060", "").split())        # the invisible word joiners
    for shown in ('<img src=x onerror="document.title=`pwned-img`">', "<iframe srcdoc=", "**bold**",
                  "![pic](http://127.0.0.1:1/armtwin-xss.png)", "[link](javascript:armtwinXss)",
                  "www.armtwin-xss.example", "{alert(1)}"):
        assert shown in text, f"{shown!r} not shown as text"


def evaluate_when(url: str, profile, expression: str, ready, timeout: float = 90.0) -> dict:
    """Open ``url`` in headless Chromium and evaluate ``expression`` (a JSON string) over the
    DevTools protocol until ``ready(result)``; return that result (a few seconds after it, so a
    late script would have run too)."""
    from websockets.sync.client import connect

    from test_view_browser import CHROMIUM_FLAGS, chromium, devtools_page

    proc = subprocess.Popen([chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--window-size=800,600",
                             "--remote-debugging-port=0", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + timeout
    try:
        with connect(devtools_page(proc, profile, deadline), max_size=None, open_timeout=10) as ws:
            n, settled = 0, None
            while True:
                assert time.monotonic() < deadline, "the page never showed the read-out"
                n += 1
                ws.send(json.dumps({"id": n, "method": "Runtime.evaluate",
                                    "params": {"expression": expression, "returnByValue": True}}))
                while (reply := json.loads(ws.recv(timeout=30))).get("id") != n:
                    pass
                value = reply.get("result", {}).get("result", {}).get("value")
                result = json.loads(value) if isinstance(value, str) else None
                if result is not None and ready(result):
                    if settled is None:
                        settled = time.monotonic()
                    elif time.monotonic() - settled > 2.0:
                        return result
                time.sleep(0.25)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
