"""The live print view in a real `octoprint serve`: the small panel processed with a syringe that
needs a refill before its block, printed on the Virtual Printer; the state followed through every
phase, the refill entered (a refused and a real amount), pause, resume, a cancel mid-block, a crash
and restart mid-print, the plugin's OctoPrint events received by a small listener plugin, and the
sidebar, the navbar, the refill dialog and the 3D view in headless Chromium."""

import json
import math
import os
import time

import pytest

from octoserver import USER_KEY

#: A plugin of the tests' own: it writes the events other plugins would react to, one JSON line each.
LISTENER = '''
import json, os, time
import octoprint.plugin

class Listener(octoprint.plugin.EventHandlerPlugin):
    def on_event(self, event, payload):
        if event.startswith("plugin_magnetophoretic_") or event in ("PrintPaused", "PrintResumed", "PrintDone",
                                                                     "PrintCancelled", "PrintStarted"):
            with open(os.path.join(self.get_plugin_data_folder(), "events.jsonl"), "a") as f:
                f.write(json.dumps({"event": event, "payload": payload, "t": time.time()}) + "\\n")

__plugin_name__ = "Event listener (tests)"
__plugin_pythoncompat__ = ">=3,<4"
__plugin_implementation__ = Listener()
'''

#: The syringe holds 0.15 ml at the start: the 4 cells and the purge need more, so the block
#: stops for a refill first; 1 ml fits the block.
SYRINGE = {"initial_ml": 0.15, "capacity_ml": 1.0, "reserve_ml": 0.05}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from octoserver import Server

    srv = Server(tmp_path_factory.mktemp("octoprint"), plugins={"mag_listener": LISTENER},
                 plugin_settings={"magnetophoretic": {"syringe": SYRINGE}})
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def small_design(panel_factory):
    return panel_factory(name="tiny", width=14.0, height=14.0, shape="square", size=4.0, gap=1.0, depth=1.6,
                         screen=0.6, margin=1.5)


@pytest.fixture(scope="module")
def live(server, small_design, curaengine, tmp_path_factory):
    """The server ready to print: the design stored, the profile fixed, connected; the processed
    file's name."""
    from geometry.bundle import load_design

    d = load_design(small_design)
    sliced = curaengine.slice_models([os.path.join(d.folder, d.body_file)],
                                     str(tmp_path_factory.mktemp("gcode") / "tiny.gcode"), speed_print=120,
                                     speed_travel=250, infill_sparse_density=10)
    assert server.upload_design(small_design).status_code == 200
    assert server.command("fix_profile").status_code == 200
    server.connect()
    r = server.upload(sliced, name="live.gcode")
    assert r.status_code == 201, r.text
    server.wait(lambda: os.path.isfile(server.uploads("live.mag.gcode")), 120)
    text = open(server.uploads("live.mag.gcode")).read()
    assert text.count(";MAGNETOPHORETIC INJECT") == 4 and "@pause" in text and ";MAGNETOPHORETIC REFILL" in text
    return "live.mag.gcode"


def _state(server, key=None):
    r = server.get("/plugin/magnetophoretic/print", **({} if key is None else {"key": key}))
    assert r.status_code == 200, r.text
    return r.json()["state"]


def _events(server):
    path = os.path.join(server.basedir, "data", "mag_listener", "events.jsonl")
    if not os.path.isfile(path):
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def _start(server, name):
    r = server.post("/api/files/local/" + name, json={"command": "select", "print": True})
    assert r.status_code == 204, r.text
    server.wait(lambda: (_state(server) or {}).get("file") == name and _state(server).get("blocks") == 1
                and not _state(server).get("ended"), 60)


def _job_state(server):
    return server.get("/api/job").json()["state"]


def _wait_ended(server):
    server.wait(lambda: _job_state(server) in ("Operational",) and (_state(server) or {}).get("ended"), 300, 0.2)


def test_a_print_is_followed_through_its_refill_to_every_cell_filled(server, live):
    """Every phase in order, the refill dialog's amount checked (NaN, more than the syringe holds,
    a word: refused, the print stays paused), a real amount resumes it, every cell filled at the
    end; how far the state lags OctoPrint's file position, measured."""
    start = len(_events(server))
    began = time.time()
    _start(server, live)
    seen, lags = [], []
    deadline = time.time() + 300
    while time.time() < deadline:
        s = _state(server)
        job = server.get("/api/job").json()
        filepos = (job.get("progress") or {}).get("filepos")
        if filepos is not None and s.get("position") is not None and not s.get("ended"):
            lags.append(filepos - s["position"])
        if not seen or seen[-1] != s["phase"]:
            seen.append(s["phase"])
        if s["phase"] == "refill" and s["paused"] == "refill":
            break
        time.sleep(0.05)
    else:
        raise AssertionError("no refill pause: %s" % seen)
    print("refill pause %.1f s after the start" % (time.time() - began))
    assert _job_state(server).startswith("Paused")
    assert s["waiting"] and s["next_refill"]["block"] == 1 and s["syringe_ml"] == pytest.approx(0.15)
    assert s["next_refill"]["load_ml"] == 1.0 and 0 < s["next_refill"]["need_ml"] < 1.0
    # refused amounts say why; the print stays paused
    import requests

    for bad in ('"nan"', "NaN", "Infinity", "5.0", "0", "-1", '"a lot"', "null", "[1]", "1e400"):
        r = requests.post(server.url + "/plugin/magnetophoretic/print", data='{"action": "refill", "loaded_ml": %s}' % bad,
                          headers=dict(server.headers(), **{"Content-Type": "application/json"}), timeout=30)
        assert r.status_code == 400, (bad, r.text)
        assert "ml" in r.json()["error"]
    assert _job_state(server).startswith("Paused")
    # without a login: neither the state nor a refill; a user of the users group reads it
    assert server.get("/plugin/magnetophoretic/print", key=None).status_code == 403
    r = server.post("/plugin/magnetophoretic/print", json={"action": "refill", "loaded_ml": 0.9}, key=None)
    assert r.status_code in (400, 403) and _job_state(server).startswith("Paused")  # (CSRF, or the permission)
    assert _state(server, key=USER_KEY)["phase"] == "refill"
    r = server.post("/plugin/magnetophoretic/print", json={"action": "refill", "loaded_ml": 0.9})
    assert r.status_code == 200 and r.json()["resumed"] is True and r.json()["short"] is False, r.text
    while time.time() < deadline:
        s = _state(server)
        if seen[-1] != s["phase"]:
            seen.append(s["phase"])
        if s.get("ended"):
            break
        time.sleep(0.02)
    _wait_ended(server)
    print("done %.1f s after the start" % (time.time() - began))
    s = _state(server)
    assert s["phase"] == "done" and s["ended"] == "done"
    assert s["cells_done"] == s["cells"] == 4 and s["blocks_done"] == 1 and s["unfilled"] == []
    liquid = s["liquid_used_ml"]
    assert s["syringe_ml"] == pytest.approx(0.9 - liquid, abs=1e-3)
    order = ["plastic", "refill", "to_dump", "purging", "injecting", "wiping", "plastic", "done"]
    assert [p for p in order if p in seen] == [p for p in seen if p in order]  # never out of order
    assert {"refill", "injecting", "done"} <= set(seen), seen
    # the events a notification or logging plugin gets, with their payloads
    events = [e for e in _events(server)[start:] if e["event"].startswith("plugin_")]
    names = [e["event"] for e in events]
    assert names == ["plugin_magnetophoretic_refill", "plugin_magnetophoretic_refilled",
                     "plugin_magnetophoretic_block_started", "plugin_magnetophoretic_block_finished"] or \
        names == ["plugin_magnetophoretic_block_started", "plugin_magnetophoretic_refill",
                  "plugin_magnetophoretic_refilled", "plugin_magnetophoretic_block_finished"], names
    payloads = {e["event"].rsplit("_", 2)[-2] + "_" + e["event"].rsplit("_", 1)[-1]: e["payload"] for e in events}
    assert payloads["block_started"]["file"] == live and payloads["block_started"]["block"] == 1
    assert len(payloads["block_started"]["cells"]) == 4
    assert payloads["magnetophoretic_refill"]["load_ml"] == 1.0
    assert payloads["magnetophoretic_refilled"]["loaded_ml"] == 0.9
    assert payloads["block_finished"]["cells_done"] == 4
    lag = max(lags) if lags else 0
    print("state behind OctoPrint's file position: at most %d bytes over %d samples" % (lag, len(lags)))
    t = time.perf_counter()
    for _ in range(20):
        _state(server)
    print("GET /print: %.1f ms a request" % ((time.perf_counter() - t) / 20 * 1000))


def test_pause_resume_and_a_cancel_mid_block_name_the_cells_left_unfilled(server, live):
    start = len(_events(server))
    _start(server, live)
    server.wait(lambda: _state(server)["phase"] == "refill" and _state(server)["paused"] == "refill", 300, 0.05)
    assert server.post("/plugin/magnetophoretic/print", json={"action": "refill", "loaded_ml": 1}).status_code == 200
    server.wait(lambda: _state(server)["cells_done"] >= 1, 120, 0.02)
    pause = lambda: server.post("/api/job", json={"command": "pause", "action": "pause"}).status_code  # noqa: E731
    assert pause() == 204
    server.wait(lambda: _state(server)["paused"] == "user", 30)
    paused = _state(server)
    time.sleep(1.0)
    again = _state(server)
    assert again["cells_done"] == paused["cells_done"] and again["position"] == paused["position"]
    assert server.post("/api/job", json={"command": "pause", "action": "resume"}).status_code == 204
    server.wait(lambda: _state(server)["paused"] is None, 30)
    server.wait(lambda: _state(server)["cells_done"] > paused["cells_done"], 60, 0.02)
    assert pause() == 204  # and cancelled while paused inside the block
    server.wait(lambda: _state(server)["paused"] == "user", 30)
    inside = _state(server)
    assert inside["cells_done"] < 4 and inside["phase"] in ("injecting", "to_dump", "purging"), inside
    assert server.post("/api/job", json={"command": "cancel"}).status_code == 204
    _wait_ended(server)
    s = _state(server)
    assert s["ended"] == "cancelled" and s["phase"] == "cancelled"
    assert s["cells_done"] == inside["cells_done"] and len(s["unfilled"]) == 4 - s["cells_done"]
    event = [e for e in _events(server)[start:] if e["event"] == "plugin_magnetophoretic_cells_unfilled"]
    assert event and event[-1]["payload"]["cells"] == s["unfilled"] and event[-1]["payload"]["reason"] == "cancelled"
    # the needle is raised by the cancel, whatever the state said
    assert server.get("/api/plugin/magnetophoretic").json()["needle_down"] is False


def test_a_crash_mid_print_and_a_restart_keep_where_it_stood(server, live):
    """OctoPrint killed while the block runs (a power cut, a crash): after the restart the state
    says interrupted, with the cells filled by then and the ones left unfilled."""
    _start(server, live)
    server.wait(lambda: _state(server)["phase"] == "refill" and _state(server)["paused"] == "refill", 300, 0.05)
    assert server.post("/plugin/magnetophoretic/print", json={"action": "refill", "loaded_ml": 1}).status_code == 200
    server.wait(lambda: _state(server)["phase"] == "injecting", 120, 0.02)
    assert server.post("/api/job", json={"command": "pause", "action": "pause"}).status_code == 204
    server.wait(lambda: _state(server)["paused"] == "user", 30)
    time.sleep(0.5)  # the state on disk is written by a thread of its own
    before = _state(server)
    server.proc.kill()
    server.proc.wait(20)
    server.launch()
    server.wait_ready()
    server.wait(lambda: "cells_done" in (_state(server) or {}), 30)  # the file read again after the start
    after = _state(server)
    assert after["ended"] == "interrupted" and after["phase"] == "interrupted"
    assert after["cells_done"] == before["cells_done"] and after["position"] == before["position"]
    assert len(after["unfilled"]) == 4 - before["cells_done"]
    assert after["syringe_ml"] == pytest.approx(before["syringe_ml"])
    # the needle's mount keeps its place through the crash: the next print is held until it is raised
    assert server.get("/api/plugin/magnetophoretic").json()["needle_down"] is True
    server.connect()
    _start(server, live)
    server.wait(lambda: _state(server)["paused"] == "needle", 30)
    assert _job_state(server).startswith("Paused")
    assert server.post("/api/job", json={"command": "cancel"}).status_code == 204
    _wait_ended(server)
    assert server.get("/api/plugin/magnetophoretic").json()["needle_down"] is False  # the cancel raised it


def test_the_state_is_pushed_to_browsers_and_shown(server, live, browser):
    """The sidebar, the navbar and the 3D view follow a print; the refill dialog refuses a word
    beside its field and resumes the print with a real amount; a reload mid-print shows the same."""
    from browser import ARTIFACTS, logged_in_page

    with logged_in_page(browser, server) as page:
        _start(server, live)
        page.wait_for_selector("#mag-print-phase", state="visible", timeout=60000)
        page.wait_for_selector("#magnetophoretic_refill_modal", state="visible", timeout=300000)
        assert "Load the syringe to 1.00 ml" in page.inner_text("#mag-refill-text")
        assert "waiting for the syringe refill" in page.inner_text("#mag-print-phase")
        assert page.inner_text("#mag-print-syringe").startswith("0.15 ml of 1.00 ml")
        page.screenshot(path=os.path.join(ARTIFACTS, "print-refill.png"))
        page.fill("#mag-refill-ml", "lots")
        page.click("#mag-refill-submit")
        page.wait_for_selector("#mag-refill-error", state="visible", timeout=10000)
        assert "number of ml" in page.inner_text("#mag-refill-error")
        assert _job_state(server).startswith("Paused")
        # a reload mid-print: the same state from the server
        page.reload(wait_until="domcontentloaded")
        page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
        page.wait_for_selector("#magnetophoretic_refill_modal", state="visible", timeout=30000)
        assert page.inner_text("#mag-print-blocks") == "0 / 1" and page.inner_text("#mag-print-cells") == "0 / 4"
        # every state the server pushes to this page from now on, as its phases
        page.evaluate("""() => {
            window.magPhases = [];
            OctoPrint.socket.onMessage("plugin", function (message) {
                var d = message.data || {};
                if (d.plugin !== "magnetophoretic" || !d.data || d.data.type !== "print" || !d.data.state) return;
                var phase = d.data.state.phase;
                if (window.magPhases[window.magPhases.length - 1] !== phase) window.magPhases.push(phase);
            });
        }""")
        # the 3D view behind the dialog (the tab shown as the navbar's link shows it): no cell filled yet
        page.evaluate("() => $('a[href=\"#tab_plugin_magnetophoretic\"]').tab('show')")
        page.wait_for_selector('#mag-print-view[data-painted]:not([data-painted="0"])', timeout=120000)
        dark = [_dark_share(page)]
        page.fill("#mag-refill-ml", "0.95")
        page.click("#mag-refill-submit")
        page.wait_for_selector("#magnetophoretic_refill_modal", state="hidden", timeout=10000)
        page.click("#mag-navbar")  # the tab with the 3D view
        # paused inside the block: the sidebar, the navbar and the view as the README shows them
        page.wait_for_function("() => +document.querySelector('#mag-print-count-filled').innerText >= 1",
                               timeout=120000)
        assert server.post("/api/job", json={"command": "pause", "action": "pause"}).status_code == 204
        page.wait_for_function("() => document.querySelector('#mag-print-phase').innerText.indexOf('paused') > 0",
                               timeout=30000)
        s = _state(server)
        assert page.inner_text("#mag-print-cells") == "%d / 4" % s["cells_done"]
        # (the pause can land after the block's last move, on a busy host: then the navbar counts
        # the blocks done)
        navbar = ("Block 1/1 · %d/4 cells" if s.get("block") else "1/1 blocks · %d/4 cells") % s["cells_done"]
        assert page.inner_text("#mag-navbar").strip().startswith(navbar), (page.inner_text("#mag-navbar"), s)
        dark.append(_dark_share(page))
        page.locator("#sidebar_plugin_magnetophoretic_wrapper").screenshot(path=os.path.join(ARTIFACTS, "print-sidebar.png"))
        page.locator("#mag-print-view").screenshot(path=os.path.join(ARTIFACTS, "print-3d.png"))
        page.screenshot(path=os.path.join(ARTIFACTS, "print-paused.png"))
        assert server.post("/api/job", json={"command": "pause", "action": "resume"}).status_code == 204
        _wait_ended(server)
        page.wait_for_function("() => document.querySelector('#mag-print-phase').innerText.indexOf('Done') === 0",
                               timeout=30000)
        assert page.inner_text("#mag-print-cells") == "4 / 4"
        phases = page.evaluate("() => window.magPhases")
        phases = phases[1:] if phases[:1] == ["refill"] else phases  # (the refill entered, pushed at once)
        assert phases == ["to_dump", "purging", "injecting", "wiping", "plastic", "done"], phases
        dark.append(_dark_share(page))
        if s["cells_done"] < 4:  # paused with cells still to fill: the view darkened step by step
            assert dark[0] < dark[1] < dark[2], dark
        assert dark[0] < dark[2], dark
        page.screenshot(path=os.path.join(ARTIFACTS, "print-done.png"))
        assert not page.errors, page.errors


def _dark_share(page):
    """The share of the 3D view's pixels that are the filled cells' near-black."""
    return page.evaluate("""() => {
        const c = document.querySelector('#mag-print-view canvas');
        const g = c.getContext('webgl2') || c.getContext('webgl');
        const w = g.drawingBufferWidth, h = g.drawingBufferHeight, px = new Uint8Array(w * h * 4);
        g.readPixels(0, 0, w, h, g.RGBA, g.UNSIGNED_BYTE, px);
        let dark = 0;
        for (let i = 0; i < px.length; i += 4) if (px[i] < 70 && px[i + 1] < 70 && px[i + 2] < 70) dark++;
        return dark / (w * h);
    }""")
