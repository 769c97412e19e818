"""The settings tab and the injector panel in headless Chromium, on a real OctoPrint server."""

import os
import time

import pytest

from browser import ARTIFACTS, logged_in_page, open_settings


@pytest.fixture(scope="module")
def page(browser, server):
    with logged_in_page(browser, server) as page:
        yield page


def test_settings_tab_renders_edits_and_saves(page, server):
    open_settings(page)
    # the profile problem is shown where the user looks, with the fix
    page.wait_for_selector("#magnetophoretic_fix_profile", state="visible", timeout=30000)
    page.screenshot(path=os.path.join(ARTIFACTS, "settings-profile-problem.png"), full_page=False)
    page.click("#magnetophoretic_fix_profile")
    page.wait_for_selector("#magnetophoretic_fix_profile", state="hidden", timeout=30000)
    # every setting of the engine's table has an input, but the printer's volume, which comes
    # from OctoPrint's printer profile
    from octoprint_magnetophoretic.engine.settings import TABLE

    for spec in TABLE:
        shown = page.query_selector("#magnetophoretic-" + spec.key.replace(".", "-"))
        assert bool(shown) == (spec.group != "machine"), spec.key
    # choices read as words (the value they store beside them), a help text keeps its example
    options = page.eval_on_selector_all("#magnetophoretic-planning-strategy option", "os => os.map(o => o.innerText)")
    assert options == ["each cell at its highest layer (the paper's rule) (highest)", "as few stops as possible (fewest_stops)"]
    assert "name.mag.gcode" in page.inner_text("#magnetophoretic_settings")
    # the long page has its sections to jump to
    page.click("#mag-settings-nav >> text=Drawing with the magnet")
    page.wait_for_function("() => { const r = document.getElementById('mag-settings-magnet').getBoundingClientRect();"
                           " return r.top >= 0 && r.top < window.innerHeight; }", timeout=10000)
    page.locator("#mag-settings-nav").screenshot(path=os.path.join(ARTIFACTS, "settings-sections.png"))
    # a value out of its range is marked beside its field as it is typed; a value that only the
    # settings as a whole refuse (more liquid than the syringe holds) is marked on its field in
    # the page's words (the field's label, not its key), and both clear when mended
    field = "#magnetophoretic-syringe-purge_ul"
    page.fill(field, "-5")
    page.dispatch_event(field, "change")
    page.wait_for_selector(field + "-problem", state="visible", timeout=5000)
    assert "out of range" in page.inner_text(field + "-problem")
    page.fill("#magnetophoretic-syringe-initial_ml", "500")
    page.dispatch_event("#magnetophoretic-syringe-initial_ml", "change")
    page.fill(field, "80")
    page.dispatch_event(field, "change")
    page.wait_for_selector("#magnetophoretic-syringe-initial_ml-problem", state="visible", timeout=10000)
    said = page.inner_text("#magnetophoretic-syringe-initial_ml-problem")
    assert "exceeds" in said and "syringe." not in said, said
    assert page.is_visible("#magnetophoretic-syringe-capacity_ml-problem")
    assert not page.is_visible(field + "-problem")
    page.locator("#magnetophoretic-syringe-initial_ml").scroll_into_view_if_needed()
    page.screenshot(path=os.path.join(ARTIFACTS, "settings-field-problem.png"), full_page=False)
    page.fill("#magnetophoretic-syringe-initial_ml", "30")
    page.dispatch_event("#magnetophoretic-syringe-initial_ml", "change")
    page.wait_for_selector("#magnetophoretic-syringe-initial_ml-problem", state="hidden", timeout=10000)
    # the server's own limits have their section; a worker memory limit under 256 MB is refused
    # beside its field, by its label
    page.click("#mag-settings-nav >> text=Limits")
    limit = "#magnetophoretic-processing-memory_mb"
    page.fill(limit, "100")
    page.dispatch_event(limit, "change")
    page.wait_for_selector(limit + "-problem", state="visible", timeout=10000)
    said = page.inner_text(limit + "-problem")
    assert "256" in said and "Processing memory limit" in said and "processing." not in said, said
    page.fill(limit, "1024")
    page.dispatch_event(limit, "change")
    page.wait_for_selector(limit + "-problem", state="hidden", timeout=10000)
    assert "Raspberry Pi" in page.inner_text("#mag-settings-limits")
    assert "ooze" in page.inner_text("#mag-settings-about-filament")
    page.click("#mag-settings-nav >> text=Output")
    page.fill("#magnetophoretic-syringe-purge_ul", "75")
    # the steps/ml helper: 200 steps x 16 / 8 mm pitch on a 20 mm barrel = 400 / 314.16 µl
    helper = page.locator(".magnetophoretic-helper input")
    for i, value in enumerate(["200", "16", "8", "20"]):
        helper.nth(i).fill(value)
        helper.nth(i).dispatch_event("change")
    assert page.inner_text("#magnetophoretic-helper-result") == "1273.2"
    page.click("#magnetophoretic-helper-apply")
    page.locator("#magnetophoretic_settings").scroll_into_view_if_needed()
    page.screenshot(path=os.path.join(ARTIFACTS, "settings-tab.png"), full_page=False)
    page.click("#settings_dialog > .modal-footer .btn-primary")
    page.wait_for_selector("#settings_dialog", state="hidden", timeout=30000)
    got = server.get("/api/settings").json()["plugins"]["magnetophoretic"]
    assert got["syringe"]["purge_ul"] == 75
    assert abs(float(got["syringe"]["steps_per_ml"]) - 1273.2) < 0.01
    assert server.get("/api/plugin/magnetophoretic").json()["profile_problem"] is None


def test_injector_panel_acts_on_the_printer(page, server):
    server.connect()
    page.wait_for_selector("#magnetophoretic_injector", state="visible", timeout=30000)
    page.wait_for_function("() => !document.querySelector('#magnetophoretic-mode-toggle').disabled", timeout=30000)
    assert page.inner_text("#magnetophoretic-mode").strip() == "off"
    before = len(server.serial_log())
    page.click("#magnetophoretic-mode-toggle")
    # the first move since connecting asks what must be true; Cancel moves nothing
    page.wait_for_selector(".mag-first-move", state="visible", timeout=10000)
    assert "the bed is clear" in page.inner_text(".mag-first-move")
    page.screenshot(path=os.path.join(ARTIFACTS, "injector-first-move.png"))
    page.click(".mag-first-move .modal-footer >> text=Cancel")
    page.wait_for_selector(".mag-first-move", state="hidden", timeout=10000)
    time.sleep(0.5)
    assert page.inner_text("#magnetophoretic-mode").strip() == "off" and "T1 S1" not in server.serial_log()[before:]
    page.click("#magnetophoretic-mode-toggle")
    page.wait_for_selector(".mag-first-move", state="visible", timeout=10000)
    page.click(".mag-first-move .modal-footer >> text=Move")
    page.wait_for_function("() => document.querySelector('#magnetophoretic-mode').innerText.trim() === 'on'",
                           timeout=30000)
    page.fill("#magnetophoretic-volume", "40")
    page.dispatch_event("#magnetophoretic-volume", "change")
    page.click("#magnetophoretic-prime")
    page.locator("#magnetophoretic_injector").screenshot(path=os.path.join(ARTIFACTS, "injector-panel.png"))
    server.wait(lambda: "G1 E0.04" in server.serial_log(), 20)
    page.click("#magnetophoretic-mode-toggle")
    page.wait_for_function("() => document.querySelector('#magnetophoretic-mode').innerText.trim() === 'off'",
                           timeout=30000)
    # the commands go through OctoPrint's send queue: the panel can say "off" before the printer
    # has received the tool change back
    server.wait(lambda: server.serial_log().rfind("T0 S1") > server.serial_log().find("G1 E0.04"), 20)
    log = server.serial_log()
    assert log.index("T1 S1") < log.index("G1 E0.04") < log.rindex("T0 S1")


def test_german_is_selectable(page, server):
    r = server.post("/api/settings", json={"appearance": {"defaultLanguage": "de"}})
    assert r.status_code == 200
    page.reload(wait_until="domcontentloaded")
    page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
    page.wait_for_selector("#magnetophoretic_injector", state="visible", timeout=30000)
    assert "Injektormodus" in page.inner_text("#magnetophoretic_injector")
    open_settings(page)
    text = page.inner_text("#magnetophoretic_settings")
    assert "Spritzenschritte pro ml" in text and "Motorschritte, die 1 ml abgeben" in text
    page.screenshot(path=os.path.join(ARTIFACTS, "settings-tab-de.png"), full_page=False)
    server.post("/api/settings", json={"appearance": {"defaultLanguage": "_default"}})


def test_markup_from_files_and_the_printer_stays_text(page, server, tmp_path):
    """A G-code file whose header carries markup (the refusal quotes it) and a printer reply with
    markup (an M118 echo) reach an admin's open page as notifications: shown as text, nothing
    runs, no element is made of them."""
    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    r = server.upload_design(os.path.join(sample, "panel.design.json"), overwrite=True)
    assert r.status_code == 200, r.text
    server.connect()
    evil = tmp_path / "evil.gcode"
    with open(os.path.join(sample, "panel.gcode"), encoding="utf-8") as f:
        text = f.read()
    text = text.replace(";FLAVOR:Marlin", ";FLAVOR:<img src=x id=evil1 onerror=window.__evil=1>", 1)
    evil.write_text(text, encoding="utf-8")
    assert server.upload(evil).status_code == 201
    page.wait_for_function("() => document.body.innerText.includes('<img src=x id=evil1')", timeout=60000)
    r = server.post("/api/printer/command",
                    json={"commands": ["M118 cold extrusion prevented <img src=x id=evil2 onerror=window.__evil=2>"]})
    assert r.status_code == 204
    page.wait_for_function("() => document.body.innerText.includes('<img src=x id=evil2')", timeout=60000)
    page.screenshot(path=os.path.join(ARTIFACTS, "markup-as-text.png"), full_page=False)
    assert page.evaluate("() => window.__evil === undefined")
    assert page.evaluate("() => !document.getElementById('evil1') && !document.getElementById('evil2')")


def test_the_calibration_wizard_finds_a_hidden_needle_offset(page, server):
    """A simulated user walks the calibration from the injector panel: the firmware check, then the
    XY step, jogging the needle (whose true offset the page does not know) over the target's cross
    with the wizard's 0.5 / 0.1 / 0.02 mm buttons, judging by eye as a user would (here: the true
    tip position); the value found is shown old → new and saved. It ends within 0.05 mm of the
    truth; the saved settings are put back afterwards."""
    true_offset = (31.37, 0.58)  # the needle as mounted; the settings still say (32, 0)
    target = (80.0, 40.0)
    server.connect()
    page.reload(wait_until="domcontentloaded")
    page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
    page.wait_for_selector("#magnetophoretic_injector .magnetophoretic-calibrate", state="visible", timeout=30000)
    page.click("#magnetophoretic_injector .magnetophoretic-calibrate")
    modal = "#magnetophoretic_calibration_modal "
    page.wait_for_selector(modal + ".mag-cal", state="visible", timeout=30000)
    page.wait_for_function("() => !document.querySelector('%s.mag-cal-firmware').disabled" % modal, timeout=30000)
    page.click(modal + ".mag-cal-firmware")
    page.wait_for_selector(modal + ".mag-cal-findings tr", state="visible", timeout=30000)
    assert "Marlin" in page.inner_text(modal + ".mag-cal-findings")
    page.screenshot(path=os.path.join(ARTIFACTS, "calibration-firmware.png"), full_page=False)
    # every step says what to do and offers its buttons (a picture of each for the README)
    for key in ("firmware", "steps", "drop", "xy", "wells", "places", "magnet", "first_print"):
        page.click(modal + "a[data-step='%s']" % key)
        shown = page.inner_text(modal + ".modal-body")
        assert len(shown) > 200 and page.locator(modal + ".modal-body button:visible").count() >= 2, key
        page.locator(modal.strip()).screenshot(path=os.path.join(ARTIFACTS, "calibration-step-%s.png" % key))

    page.click(modal + "a[data-step='xy']")
    page.click(modal + ".mag-cal-start-xy")
    page.wait_for_selector(modal + ".mag-cal-position", state="visible", timeout=30000)

    def nozzle():
        text = page.inner_text(modal + ".mag-cal-position")
        x, y, _ = (float(w[1:]) for w in text.split())
        return x, y

    def settle(before):
        page.wait_for_function("([sel, t]) => document.querySelector(sel).innerText !== t",
                               arg=[modal + ".mag-cal-position", before], timeout=30000)

    clicks = 0
    for _ in range(200):
        x, y = nozzle()
        off = (target[0] - (x + true_offset[0]), target[1] - (y + true_offset[1]))  # what the user sees
        axis = 0 if abs(off[0]) >= abs(off[1]) else 1
        if max(abs(off[0]), abs(off[1])) < 0.011:
            break
        step = next(s for s in (0.5, 0.1, 0.02) if s <= abs(off[axis]) + 0.011)
        page.click(modal + "[data-jog-step='%s']" % step)
        before = page.inner_text(modal + ".mag-cal-position")
        page.click(modal + ".mag-cal-jog-%s-%s" % ("xy"[axis], "plus" if off[axis] > 0 else "minus"))
        settle(before)
        clicks += 1
    page.click(modal + ".mag-cal-found")
    page.wait_for_selector(modal + ".mag-cal-proposal", state="visible", timeout=30000)
    new = {el.get_attribute("data-key"): float(el.inner_text().split()[0])
           for el in page.query_selector_all(modal + ".mag-cal-new")}
    assert abs(new["injector.tip_offset_x"] - true_offset[0]) <= 0.05, (new, clicks)
    assert abs(new["injector.tip_offset_y"] - true_offset[1]) <= 0.05, (new, clicks)
    assert page.inner_text(modal + ".mag-cal-old").startswith("32")
    page.screenshot(path=os.path.join(ARTIFACTS, "calibration-xy.png"), full_page=False)
    try:
        page.click(modal + ".mag-cal-save")
        page.wait_for_selector(modal + ".mag-cal-saved", state="visible", timeout=30000)
        assert "→" in page.inner_text(modal + ".mag-cal-saved")
        saved = server.get("/api/settings").json()["plugins"]["magnetophoretic"]["injector"]
        assert abs(saved["tip_offset_x"] - true_offset[0]) <= 0.05 and abs(saved["tip_offset_y"] - true_offset[1]) <= 0.05
        page.click(modal + ".mag-cal-finish")
        page.wait_for_selector(modal + ".mag-cal-position", state="hidden", timeout=30000)
    finally:
        server.post("/api/settings", json={"plugins": {"magnetophoretic": {"injector": {"tip_offset_x": 32.0,
                                                                                      "tip_offset_y": 0.0}}}})
    print("calibration: %d jog clicks, offset error %.3f / %.3f mm" % (
        clicks, new["injector.tip_offset_x"] - true_offset[0], new["injector.tip_offset_y"] - true_offset[1]))
    assert not page.errors, page.errors


def test_the_calibration_wizard_shows_on_first_run_once(browser, tmp_path):
    """On the plugin's first run OctoPrint's wizard dialog holds the calibration (the same steps as
    the modal); finishing it marks it done, and the next visit goes straight to the page."""
    from octoserver import Server

    srv = Server(tmp_path / "first-run", calibration_seen=False)
    srv.start()
    try:
        assert srv.get("/api/setup/wizard").json()["magnetophoretic"]["required"] is True
        with logged_in_page(browser, srv) as first:
            first.wait_for_selector("#wizard_dialog", state="visible", timeout=60000)
            first.wait_for_selector("#wizard_plugin_magnetophoretic .mag-cal-steps", state="visible", timeout=30000)
            assert "1 Firmware" in first.inner_text("#wizard_plugin_magnetophoretic")
            first.screenshot(path=os.path.join(ARTIFACTS, "calibration-first-run.png"), full_page=False)
            first.click("#wizard_dialog .button-finish")
            first.wait_for_selector("#wizard_dialog", state="hidden", timeout=30000)
            assert not first.errors, first.errors
        srv.wait(lambda: srv.get("/api/settings").json()["plugins"]["magnetophoretic"]["calibration"]["done"], 30)
        assert srv.get("/api/setup/wizard").json()["magnetophoretic"]["required"] is False
    finally:
        srv.stop()
