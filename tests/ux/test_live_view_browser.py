"""The live-view link `uwbf sim --viewer web` prints opens Rerun's web viewer connected to the run's stream.

A real headless Chromium (Debian's `chromium`, driven by Playwright with executable_path: Playwright's own
browser download is not used) loads the printed link during a short `uwbf sim`. It must get answers from the
viewer's gRPC stream (the link's ``?url=``) and the page must keep changing as data arrives; Rerun's welcome page, which a
link without ``?url=`` shows, stays still. Skipped with the reason where no browser is installed.
"""

from __future__ import annotations

import os
import shutil
import signal
from urllib.parse import unquote, urlparse, parse_qs

import pytest

from tests.conftest import free_port, wait_for

pytest.importorskip("rerun", reason="the viewer extra (rerun-sdk) is not installed")
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")

CHROMIUM = next((p for p in (os.environ.get("UWBF_CHROMIUM"), shutil.which("chromium"), shutil.which("chromium-browser"), "/usr/bin/chromium")
                 if p and os.path.exists(p)), None)
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader"]

pytestmark = [pytest.mark.slow, pytest.mark.skipif(CHROMIUM is None, reason="no Chromium: apt-get install chromium (.ci/run does as root)")]


def test_printed_link_opens_the_live_stream(procs, tmp_path):
    web, grpc = free_port(), free_port()
    err = open(tmp_path / "sim.err", "w")
    sim = procs.uwbf("sim", "--scenario", "paper-sim", "--viewer", "web", "--web-port", str(web), "--grpc-port", str(grpc),
                     "--duration-s", "900", "--out", str(tmp_path / "run"), "--no-figures", stderr=err)
    line = sim.stdout.readline()  # the first line on stdout is the link
    assert line.startswith("live view: http://"), (line, (tmp_path / "sim.err").read_text()[-2000:])
    url = line.split(": ", 1)[1].strip()
    stream = parse_qs(urlparse(url).query)["url"][0]
    assert stream == f"rerun+http://127.0.0.1:{grpc}/proxy" and f":{web}/" in url
    assert unquote(url.split("?url=", 1)[1]) == stream

    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)  # a fresh profile per launch
        try:
            page = browser.new_page(viewport={"width": 960, "height": 600})  # fewer pixels for the software rasterizer
            stream_responses: list[int] = []  # HTTP status of each answer from the viewer's gRPC stream
            page.on("response", lambda r: stream_responses.append(r.status) if f":{grpc}/" in r.url else None)
            page.goto(url, timeout=120_000)
            # software rendering on two busy cores: the first frame can take a minute
            shots: list[bytes] = []
            slow = [0]

            def page_moves() -> bool:
                try:
                    shots.append(page.screenshot(timeout=120_000))
                except sync_api.TimeoutError:  # a frame not rendered in time on a loaded host: try again
                    slow[0] += 1
                    return False
                return len(shots) >= 2 and shots[-1] != shots[-2] and any(s < 400 for s in stream_responses)

            try:
                wait_for(page_moves, timeout_s=600, interval_s=3.0, what="the web viewer to show the live stream")
            except AssertionError as exc:
                changed = sum(a != b for a, b in zip(shots, shots[1:]))
                raise AssertionError(f"{exc}: {len(shots)} screenshots ({changed} changed from the one before, {slow[0]} timed out), "
                                     f"stream answers {stream_responses[:10]}") from None
            assert sim.poll() is None, ("the simulation ended before the browser saw it", (tmp_path / "sim.err").read_text()[-3000:])
            (tmp_path / "live-view.png").write_bytes(shots[-1])
        finally:
            browser.close()
    # --viewer web records too: once the follower has followed for a while (two progress lines in mode follow:
    # a fast host sees the page move during the take-off), stop the run (Ctrl-C) and read the recording back
    wait_for(lambda: (tmp_path / "sim.err").read_text().count("mode follow") >= 2 or sim.poll() is not None,
             timeout_s=600, interval_s=1.0, what="two progress lines in mode follow")
    assert sim.poll() is None, ("the simulation ended before it followed", (tmp_path / "sim.err").read_text()[-3000:])
    sim.send_signal(signal.SIGINT)
    assert sim.wait(60) == 130
    err.close()
    from tests.viewer.test_viewer import read_rows

    rows = read_rows(tmp_path / "run" / "recording.rrd")[0]
    assert rows.get("world/uav1/drone", 0) > 50 and rows.get("plots/uav1/range/planar_m", 0) > 5, rows
