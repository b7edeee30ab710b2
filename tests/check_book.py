"""The built book, opened in a real browser: `make check-book` (after `make book`).

Headless Chromium (Debian's package) opens every page of book/_build/html from file:// and the
check fails when a page
- shows untypeset math (raw \\( \\[ or $$ in its rendered text, a math element MathJax did not
  replace, or a MathJax error such as an undefined macro),
- has an image or a video that does not load,
- logs a JavaScript error (an uncaught exception, console.error, a failed resource load), or
- requests anything that is not a local file (the book must read offline);
it also fails when an HTML page or a style sheet points a script, style or font at the network.
A screenshot of the top of each page is saved under build/book-screenshots/, plus one of the SAC
chapter's key equations and one of each page's video, so a person can look at them.

Chromium is driven through the DevTools protocol over a pipe (--remote-debugging-pipe), so no
driver and no network port are needed.

    python tests/check_book.py [--html book/_build/html] [--out build/book-screenshots]
"""

import argparse
import base64
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-default-apps", "--disable-extensions", "--mute-audio", "--hide-scrollbars",
]
WINDOW = (1280, 900)
LOCAL_SCHEMES = ("file:", "data:", "blob:", "about:", "chrome-error:", "devtools:")
PAGE_TIMEOUT = 60  # seconds for one page to load, typeset and decode its media
MAX_SHOWN = 12  # problems listed per page (a page without MathJax has one per equation)
# Sections photographed on their own: (page, element id, screenshot name).
SECTION_SHOTS = [
    ("chapters/05_sac.html", "key-equations", "05_sac-key-equations"),
    *((f"chapters/{chapter}.html", None, f"{chapter}-video")  # None: the first video on the page
      for chapter in ("03_ddpg", "04_td3", "05_sac", "06_ppo", "07_results")),
]

# What the page reports once MathJax has typeset it and its media have loaded (or failed).
INSPECT = r"""
(async () => {
  const deadline = Date.now() + %(timeout_ms)d;
  if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
    await MathJax.startup.promise;
  }
  const videos = [...document.querySelectorAll('video')];
  await Promise.all(videos.map(v => new Promise(done => {
    if (v.readyState >= 2 || v.error) return done();
    v.addEventListener('loadeddata', done, {once: true});
    v.addEventListener('error', done, {once: true});
    setTimeout(done, Math.max(0, deadline - Date.now()));
  })));
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  const clone = document.body.cloneNode(true);
  clone.querySelectorAll('pre, code, script, style, textarea, mjx-container').forEach(e => e.remove());
  const text = clone.textContent;
  const raw = [];
  for (const token of ['\\(', '\\[', '$$']) {
    const at = text.indexOf(token);
    if (at >= 0) raw.push(text.slice(Math.max(0, at - 40), at + 60).replace(/\s+/g, ' '));
  }
  return {
    title: document.title,
    raw_math: raw,
    untypeset: [...document.querySelectorAll('.math')]
      .filter(e => !e.querySelector('mjx-container')).map(e => e.textContent.slice(0, 80)),
    typeset: document.querySelectorAll('mjx-container').length,
    math_errors: [...document.querySelectorAll('mjx-merror')].map(e =>
      (e.getAttribute('data-mjx-error') || e.textContent).slice(0, 80)),
    broken_images: [...document.images].filter(i => !(i.complete && i.naturalWidth > 0))
      .map(i => i.src.slice(0, 120)),
    images: document.images.length,
    broken_videos: videos.filter(v => v.error || v.readyState < 2)
      .map(v => `video ${videos.indexOf(v)}: readyState ${v.readyState}, error ${v.error ? v.error.code : null}`),
    videos: videos.length,
    height: Math.ceil(document.documentElement.scrollHeight),
  };
})()
"""
# Remote resources a page or style sheet could load: <script src>, <link href> (style sheets,
# preloaded fonts, icons), <img src>, CSS @import and url().
REMOTE_IN_HTML = re.compile(
    r"<(?:script|link|img|source|video|audio|iframe)\b[^>]*?\b(?:src|href)\s*=\s*[\"']?((?:https?:)?//[^\"'\s>]+)",
    re.IGNORECASE)
REMOTE_IN_CSS = re.compile(r"(?:@import\s+|url\(\s*)[\"']?((?:https?:)?//[^\"')\s]+)", re.IGNORECASE)


class Browser:
    """Headless Chromium and one tab, spoken to in DevTools protocol messages over a pipe."""

    def __init__(self, binary: str):
        self.profile = tempfile.mkdtemp(prefix="minirl-chromium-")
        to_browser_r, self.to_browser = os.pipe()
        self.from_browser, from_browser_w = os.pipe()

        # Chromium reads commands from fd 3 and writes replies to fd 4; close_fds would close them.
        def pipe_fds():
            r, w = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(r, 3)
            os.dup2(w, 4)

        self.process = subprocess.Popen(
            [binary, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}",
             f"--window-size={WINDOW[0]},{WINDOW[1]}", "--remote-debugging-pipe", "about:blank"],
            preexec_fn=pipe_fds, close_fds=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self.next_id = 0
        self.replies: dict[int, queue.Queue] = {}
        self.events: list[dict] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Network", "Log"):
            self.call(f"{domain}.enable", session=True)
        self.call("Emulation.setDeviceMetricsOverride", session=True, width=WINDOW[0],
                  height=WINDOW[1], deviceScaleFactor=1, mobile=False)

    def _read(self):
        buffer = b""
        with os.fdopen(self.from_browser, "rb", buffering=0) as pipe:
            while chunk := pipe.read(1 << 16):
                buffer += chunk
                *messages, buffer = buffer.split(b"\0")
                for raw in messages:
                    message = json.loads(raw)
                    if "id" in message:
                        if waiting := self.replies.get(message["id"]):
                            waiting.put(message)
                    else:
                        with self.lock:
                            self.events.append(message)

    def call(self, method: str, session: bool = False, timeout: float = PAGE_TIMEOUT, **params):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        replies = self.replies[self.next_id] = queue.Queue()
        os.write(self.to_browser, json.dumps(message).encode() + b"\0")
        try:
            reply = replies.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"Chromium did not answer {method} within {timeout} s") from None
        finally:
            self.replies.pop(message["id"], None)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error'].get('message')}")
        return reply["result"]

    def take_events(self) -> list[dict]:
        with self.lock:
            events, self.events = self.events, []
        return events

    def wait_for(self, method: str, timeout: float = PAGE_TIMEOUT) -> list[dict]:
        """Events until (and with) the first `method` event; raise after `timeout` seconds."""
        seen, deadline = [], time.monotonic() + timeout
        while time.monotonic() < deadline:
            seen += self.take_events()
            if any(e["method"] == method for e in seen):
                return seen
            time.sleep(0.05)
        raise TimeoutError(f"no {method} within {timeout} s")

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", session=True, expression=expression,
                           awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"page script failed: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def screenshot(self, path: Path, clip: dict | None = None) -> None:
        params = {"format": "png"}
        if clip:
            params["clip"] = {**clip, "scale": 1}
        data = self.call("Page.captureScreenshot", session=True, **params)["data"]
        path.write_bytes(base64.b64decode(data))

    def close(self):
        try:
            self.call("Browser.close", timeout=10)
        except (TimeoutError, RuntimeError, OSError):
            pass
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
        shutil.rmtree(self.profile, ignore_errors=True)


def problems_in_events(events: list[dict]) -> list[str]:
    found = []
    for e in events:
        p = e.get("params", {})
        if e["method"] == "Network.requestWillBeSent":
            url = p["request"]["url"]
            if not url.startswith(LOCAL_SCHEMES):
                found.append(f"network request: {url[:160]}")
        elif e["method"] == "Runtime.exceptionThrown":
            details = p["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text")
            found.append(f"JavaScript exception: {str(text).splitlines()[0][:200]}")
        elif e["method"] == "Runtime.consoleAPICalled" and p["type"] in ("error", "assert"):
            args = " ".join(str(a.get("value", a.get("description", ""))) for a in p["args"])
            found.append(f"console.{p['type']}: {args[:200]}")
        elif e["method"] == "Log.entryAdded" and p["entry"]["level"] == "error":
            entry = p["entry"]
            found.append(f"browser error: {entry['text'][:160]} {entry.get('url', '')[:120]}")
    return found


def problems_in_report(report: dict) -> list[str]:
    found = [f"raw math in the text: ...{snippet}..." for snippet in report["raw_math"]]
    found += [f"math MathJax did not typeset: {t!r}" for t in report["untypeset"]]
    found += [f"MathJax error: {t!r}" for t in report["math_errors"]]
    found += [f"image did not load: {src}" for src in report["broken_images"]]
    found += [f"video did not load: {state}" for state in report["broken_videos"]]
    return found


def static_remote_references(html_root: Path) -> list[str]:
    """Remote scripts, styles, fonts and images named in the built HTML and CSS files."""
    found = []
    for path in sorted(html_root.rglob("*.html")) + sorted(html_root.rglob("*.css")):
        pattern = REMOTE_IN_CSS if path.suffix == ".css" else REMOTE_IN_HTML
        for url in sorted(set(pattern.findall(path.read_text(errors="replace")))):
            found.append(f"{path.relative_to(html_root)}: refers to {url[:160]}")
    return found


def pages(html_root: Path) -> list[Path]:
    """Every HTML page of the book (not the copied sources or the static assets)."""
    skip = {"_static", "_sources", "_images", "_downloads", "jupyter_execute"}
    return sorted(p for p in html_root.rglob("*.html")
                  if not skip.intersection(p.relative_to(html_root).parts))


def find_chromium() -> str:
    """Chromium's path, installing Debian's package first when there is none (as root)."""
    for name in ("chromium", "chromium-browser"):
        if path := shutil.which(name):
            return path
    if shutil.which("apt-get") and os.geteuid() == 0:
        print("check-book: installing Chromium from Debian (apt-get install chromium)", flush=True)
        environment = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        for command in (["apt-get", "update", "-qq"],
                        ["apt-get", "install", "-y", "-qq", "chromium"]):
            done = subprocess.run(command, env=environment, capture_output=True, text=True)
            if done.returncode != 0:
                raise FileNotFoundError(f"{' '.join(command)} failed:\n{done.stdout}{done.stderr}")
        if path := shutil.which("chromium"):
            return path
    raise FileNotFoundError("no Chromium on PATH; `apt-get install -y chromium` installs it")


def section_screenshot(browser: Browser, element_id: str | None, path: Path) -> bool:
    """Photograph the section `element_id`, or the first video's figure (seeked to 12 s, when
    the walkers are under way), with the sticky header hidden; False when there is none."""
    selector = (f"document.getElementById({json.dumps(element_id)})" if element_id else
                "(document.querySelector('figure.minirl-video') || document.querySelector('video'))")
    height = browser.evaluate(f"""(async () => {{
        const e = {selector};
        if (!e) return null;
        for (const other of document.querySelectorAll('*')) {{
            const position = getComputedStyle(other).position;
            if (position === 'fixed' || position === 'sticky') other.style.visibility = 'hidden';
        }}
        const video = e.tagName === 'VIDEO' ? e : e.querySelector('video');
        if (video && video.duration > 12) {{
            await new Promise(done => {{
                video.addEventListener('seeked', done, {{once: true}});
                setTimeout(done, 5000);
                video.currentTime = 12;
            }});
        }}
        return Math.ceil(e.getBoundingClientRect().height);
    }})()""")
    if not height:
        return False
    # A window as tall as the section shows it whole, without capturing beyond the viewport
    # (which lays the page out again and moves it).
    browser.call("Emulation.setDeviceMetricsOverride", session=True, width=WINDOW[0],
                 height=min(max(height, WINDOW[1]), 4000), deviceScaleFactor=1, mobile=False)
    rect = browser.evaluate(f"""(async () => {{
        const e = {selector};
        e.scrollIntoView({{block: 'start'}});
        await new Promise(done => setTimeout(done, 300));
        const r = e.getBoundingClientRect();
        return {{x: r.left + window.scrollX, y: r.top + window.scrollY,
                 width: r.width, height: Math.min(r.height, 4000)}};
    }})()""")
    browser.screenshot(path, rect)
    browser.call("Emulation.setDeviceMetricsOverride", session=True, width=WINDOW[0],
                 height=WINDOW[1], deviceScaleFactor=1, mobile=False)
    return True


def check(html_root: Path, out: Path) -> int:
    html_root = html_root.resolve()
    if not (html_root / "index.html").exists():
        print(f"check-book: error: {html_root}/index.html is missing; run `make book` first",
              file=sys.stderr)
        return 2
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    failures: dict[str, list[str]] = {}
    for reference in static_remote_references(html_root):
        name, _, problem = reference.partition(": ")
        failures.setdefault(name, []).append(problem)
    try:
        browser = Browser(find_chromium())
    except FileNotFoundError as exc:
        print(f"check-book: error: {exc}", file=sys.stderr)
        return 2
    all_pages = pages(html_root)
    start = time.monotonic()
    try:
        for page in all_pages:
            name = str(page.relative_to(html_root))
            browser.take_events()
            browser.call("Page.navigate", session=True, url=page.as_uri())
            problems = []
            try:
                events = browser.wait_for("Page.loadEventFired")
                report = browser.evaluate(INSPECT % {"timeout_ms": PAGE_TIMEOUT * 500})
                problems += problems_in_report(report)
            except (TimeoutError, RuntimeError) as exc:
                events, report = [], None
                problems.append(str(exc))
            time.sleep(0.2)  # let late console messages arrive
            problems += problems_in_events(events + browser.take_events())
            stem = name.removesuffix(".html").replace("/", "__")
            browser.screenshot(out / f"{stem}.png")
            for shot_page, element_id, shot_name in SECTION_SHOTS:
                if shot_page == name and not section_screenshot(browser, element_id,
                                                                out / f"{shot_name}.png"):
                    problems.append(f"no {element_id or 'video'} to photograph for {shot_name}")
            if problems:
                failures.setdefault(name, []).extend(dict.fromkeys(problems))  # once each
            summary = (f"{report['typeset']} equations, {report['images']} images, "
                       f"{report['videos']} videos" if report else "not inspected")
            print(f"check-book: {name:40s} {'FAIL' if problems else 'ok  '} {summary}")
    finally:
        browser.close()
    for name, problems in sorted(failures.items()):
        for problem in problems[:MAX_SHOWN]:
            print(f"check-book: {name}: {problem}", file=sys.stderr)
        if len(problems) > MAX_SHOWN:
            print(f"check-book: {name}: ... and {len(problems) - MAX_SHOWN} more", file=sys.stderr)
    print(f"check-book: {len(all_pages)} pages in {time.monotonic() - start:.0f} s, "
          f"{len(failures)} with problems; screenshots in {out}")
    return 1 if failures else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--html", type=Path, default=Path("book/_build/html"))
    parser.add_argument("--out", type=Path, default=Path("build/book-screenshots"))
    args = parser.parse_args(argv)
    return check(args.html, args.out)


if __name__ == "__main__":
    sys.exit(main())
