"""Open an HTML report in headless Chromium over the DevTools protocol, as a person would see it.

``check_page(path)`` loads the page, and returns the console errors and uncaught exceptions, failed resource loads,
images that did not decode, videos that did not load, and a screenshot (PNG bytes). Tests call
:func:`require_chromium` first: it skips with the reason where Debian's ``chromium`` package is not installed.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")

# Evaluated in the page once it has loaded: every <img> decoded, every <video> with metadata, and the page's size.
_MEDIA_JS = """
(async () => {
  const videos = [...document.querySelectorAll('video')];
  await Promise.all(videos.map(v => v.readyState >= 1 || v.error ? null : new Promise(r => {
    v.addEventListener('loadedmetadata', r, {once: true}); v.addEventListener('error', r, {once: true});
    setTimeout(r, 5000); })));
  return JSON.stringify({
    images: [...document.images].map(i => ({src: i.currentSrc || i.src, ok: i.complete && i.naturalWidth > 0})),
    videos: videos.map(v => ({src: v.currentSrc || (v.querySelector('source') || {}).src || v.src,
                              ok: v.readyState >= 1 && !v.error, error: v.error ? v.error.code : null})),
    height: document.documentElement.scrollHeight, text: document.body ? document.body.innerText.length : 0});
})()
"""


def find_chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def require_chromium() -> str:
    path = find_chromium()
    if path is None:
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium)")
    return path


@dataclass
class PageCheck:
    console_errors: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)
    videos: list[dict] = field(default_factory=list)
    screenshot: bytes = b""
    text_length: int = 0

    @property
    def broken_media(self) -> list[str]:
        return [m["src"] for m in self.images + self.videos if not m["ok"]]


class _Session:
    def __init__(self, ws):
        self.ws, self.next_id, self.events = ws, 0, []

    def call(self, method: str, params: dict | None = None, timeout: float = 30.0) -> dict:
        self.next_id += 1
        my_id = self.next_id
        self.ws.send(json.dumps({"id": my_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def drain(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                self.events.append(json.loads(self.ws.recv(timeout=max(0.05, deadline - time.monotonic()))))
            except TimeoutError:
                break


def check_page(path: str | Path, width: int = 1200, height: int = 1600, timeout: float = 60.0) -> PageCheck:
    """Load ``path`` (an HTML file) in headless Chromium and report what a viewer would meet."""
    from websockets.sync.client import connect

    exe = find_chromium()
    if exe is None:
        raise RuntimeError("chromium is not installed")
    url = Path(path).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="tavi-chromium-", ignore_cleanup_errors=True) as profile:
        proc = subprocess.Popen(
            [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--mute-audio",
             "--remote-debugging-port=0", "--remote-allow-origins=*", f"--user-data-dir={profile}",
             f"--window-size={width},{height}", "--allow-file-access-from-files", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            port_file = Path(profile) / "DevToolsActivePort"
            deadline = time.monotonic() + timeout
            while not (port_file.is_file() and port_file.read_text().strip()):
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("chromium did not start")
                time.sleep(0.05)
            port = int(port_file.read_text().split()[0])
            import urllib.request

            deadline = time.monotonic() + timeout
            while True:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                    pages = [t for t in json.loads(r.read()) if t.get("type") == "page"]
                if pages or time.monotonic() > deadline:
                    break
                time.sleep(0.05)
            with connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=timeout) as ws:
                s = _Session(ws)
                for domain in ("Page", "Runtime", "Log", "Network"):
                    s.call(f"{domain}.enable")
                s.call("Page.navigate", {"url": url})
                deadline = time.monotonic() + timeout
                while not any(e.get("method") == "Page.loadEventFired" for e in s.events):
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"{path}: the page did not finish loading in {timeout} s")
                    s.drain(0.2)
                media = s.call("Runtime.evaluate", {"expression": _MEDIA_JS, "awaitPromise": True,
                                                    "returnByValue": True})
                info = json.loads(media["result"]["value"])
                s.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": min(int(info["height"]),
                                                              8000), "deviceScaleFactor": 1, "mobile": False})
                shot = s.call("Page.captureScreenshot", {"format": "png"})
                s.drain(0.2)
        finally:
            try:  # chromium and its helper processes (one session)
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=10)
    check = PageCheck(images=info["images"], videos=info["videos"], screenshot=base64.b64decode(shot["data"]),
                      text_length=info["text"])
    for e in s.events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            check.console_errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p["args"]))
        elif m == "Runtime.exceptionThrown":
            check.console_errors.append(p["exceptionDetails"].get("text", "exception"))
        elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
            check.console_errors.append(f"{p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif m == "Network.loadingFailed":
            check.failed_requests.append(f"{p.get('errorText')} (request {p.get('requestId')})")
    return check


def screenshot_is_blank(png: bytes, tolerance: float = 2.0) -> bool:
    """True when the screenshot is (nearly) one colour."""
    import io

    import numpy as np
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float32)
    return float(a.std()) < tolerance
