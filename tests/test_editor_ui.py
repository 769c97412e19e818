"""The design editor tab in headless Chromium on a real OctoPrint with the Virtual Printer: the
Stanford bunny from upload to a print of its injected G-code, and bad input in the UI."""

import os
import time

import numpy as np
import pytest

from browser import ARTIFACTS, logged_in_page, open_settings
from octoprint_magnetophoretic.engine import mark
from conftest import MODELS, ROOT

BUNNY = os.path.join(MODELS, "stanford-bunny.obj")


@pytest.fixture(scope="module")
def page(browser, server):
    with logged_in_page(browser, server, viewport=(1400, 1100)) as page:
        yield page


def _open_tab(page):
    if not page.is_visible("#tab_plugin_magnetophoretic_link a"):
        page.click("#tabs .tabdrop .dropdown-toggle")  # OctoPrint folds tabs that do not fit into a menu
    page.click("#tab_plugin_magnetophoretic_link a")
    page.wait_for_selector("#magnetophoretic_editor", state="visible", timeout=30000)


def _set(page, key, value):
    selector = "#mag-param-" + key
    if page.get_attribute(selector, "type") == "number":
        page.fill(selector, str(value))
        page.press(selector, "Tab")
    else:
        page.select_option(selector, str(value))


def _figures_ready(page, timeout=60000):
    page.wait_for_function("() => { const e = document.getElementById('mag-figure-cells');"
                           " return e && e.offsetParent !== null && e.textContent.length > 0; }", timeout=timeout)


def _uploads(server):
    return sorted(os.listdir(server.uploads()))


def _canvas_colours(page):
    """How many of the view's pixels are near black (dark cells), red (dark but out of reach) and
    amber (light, out of reach): read from the WebGL canvas."""
    return page.evaluate("""() => {
        const c = document.querySelector('#mag-editor-view canvas');
        const g = c.getContext('webgl2') || c.getContext('webgl');
        const w = g.drawingBufferWidth, h = g.drawingBufferHeight, px = new Uint8Array(4 * w * h);
        g.readPixels(0, 0, w, h, g.RGBA, g.UNSIGNED_BYTE, px);
        let dark = 0, red = 0, amber = 0;
        for (let i = 0; i < w * h; i++) {
            const r = px[4 * i], gr = px[4 * i + 1], b = px[4 * i + 2];
            if (r < 70 && gr < 70 && b < 70) dark++;
            if (r > 150 && gr < 90 && b < 90) red++;
            if (r > 150 && gr > 90 && gr < 190 && b < 60) amber++;
        }
        return {dark: dark, red: red, amber: amber, total: w * h};
    }""")


def _canvas_shows(page, enough, timeout=15.0):
    """`_canvas_colours` once `enough(colours)` holds, or the last read after `timeout` s: the view
    draws the answer on its next frames, later on a busy host (a fixed 300 ms wait read a frame
    without the dark cells in one fresh CI run)."""
    end = time.time() + timeout
    while True:
        colours = _canvas_colours(page)
        if enough(colours) or time.time() > end:
            return colours
        page.wait_for_timeout(200)


def _drawn(page, picture):
    """Wait until the Draw step shows its answer for `picture` (checkerboard, upload:NAME…)."""
    try:
        page.wait_for_function("(p) => document.getElementById('mag-draw-summary').getAttribute('data-picture') === p"
                               " && !document.querySelector('#mag-draw .fa-spinner').offsetParent", arg=picture,
                               timeout=120000)
    except Exception as exc:  # say what the page shows instead of a bare timeout
        raise AssertionError("no answer for %s: the step shows %r, error %r, page errors %s" % (
            picture, page.get_attribute("#mag-draw-summary", "data-picture"), page.inner_text("#mag-draw-error"),
            page.errors)) from exc


def test_bunny_from_upload_to_a_print(page, server, curaengine):
    server.command("fix_profile")
    server.connect()
    _open_tab(page)
    # 1. upload the model from the tab
    page.set_input_files("#mag-editor-upload", BUNNY)
    page.click("#mag-editor-upload-button")
    page.wait_for_function("() => document.getElementById('mag-editor-model').value === 'stanford-bunny.obj'",
                           timeout=60000)
    # 2. configure: the scan is y-up, 60 mm, hexagons of 4 mm
    _set(page, "up", "y")
    _set(page, "model_size", 60)
    _set(page, "shape", "hexagon")
    _set(page, "cell_size", 4)
    _figures_ready(page)
    page.wait_for_function("() => !document.querySelector('.magnetophoretic-view-busy').offsetParent", timeout=60000)
    cells = int(page.inner_text("#mag-figure-cells").split()[0])
    assert 200 < cells < 400
    assert page.inner_text("#mag-editor-error").strip() == ""
    # the view drew something: the canvas is not a single colour
    assert page.evaluate("""() => {
        const c = document.querySelector('#mag-editor-view canvas');
        const g = c.getContext('webgl2') || c.getContext('webgl');
        const px = new Uint8Array(4 * 64 * 64);
        g.readPixels(Math.floor(c.width / 2) - 32, Math.floor(c.height / 2) - 32, 64, 64, g.RGBA, g.UNSIGNED_BYTE, px);
        return new Set(Array.from({length: 64 * 64}, (_, i) => px[4 * i] + ',' + px[4 * i + 1])).size > 4;
    }""")
    _shot(page, "#magnetophoretic_editor", "editor-preview.png")
    # the workspace: the stepper ticks what is done and marks where the user is; the figures say
    # whose they are; the legend is the preview's
    assert _steps(page) == {"model": "done", "cells": "done", "generate": "current", "slice": "", "print": "",
                            "draw": ""}
    assert "preview of stanford-bunny.obj" in page.inner_text("#mag-figures-of")
    assert page.is_visible("#mag-legend-cells") and not page.is_visible("#mag-legend-draw")
    assert page.inner_text("#mag-view-title").startswith("Preview of stanford-bunny.obj")
    page.screenshot(path=os.path.join(ARTIFACTS, "editor-workspace.png"))
    # the view stays in sight while the steps scroll under it (a step picked in the stepper)
    page.click("#mag-stepper-slice a")
    page.wait_for_function("() => { const r = document.getElementById('mag-step-slice').getBoundingClientRect();"
                           " return r.top > 0 && r.top < window.innerHeight; }", timeout=10000)
    page.wait_for_timeout(600)
    view = page.evaluate("() => { const r = document.getElementById('mag-editor-view').getBoundingClientRect();"
                         " return [r.top, r.bottom, window.pageYOffset]; }")
    assert view[2] > 300 and 0 <= view[0] and view[1] <= 1100, view
    page.screenshot(path=os.path.join(ARTIFACTS, "editor-workspace-scrolled.png"))
    # the view's box can be made taller (its corner dragged: here its height set), the view follows
    page.evaluate("() => { document.getElementById('mag-editor-view').style.height = '420px'; }")
    page.wait_for_function("() => document.querySelector('#mag-editor-view canvas').clientHeight === 420", timeout=10000)
    page.evaluate("() => { document.getElementById('mag-editor-view').style.height = ''; window.scrollTo(0, 0); }")
    # each step's help, in place
    page.click("#mag-step-cells .mag-help-toggle")
    assert page.is_visible("#mag-help-cells") and "too close" in page.inner_text("#mag-help-cells")
    page.click("#mag-step-cells .mag-help-toggle")
    # a change of parameters updates the preview: larger cells, fewer of them
    _set(page, "cell_size", 6)
    page.wait_for_function("(n) => parseInt(document.getElementById('mag-figure-cells').textContent) < n", arg=cells,
                           timeout=30000)
    _set(page, "cell_size", 4)
    page.wait_for_function("(n) => parseInt(document.getElementById('mag-figure-cells').textContent) === n",
                           arg=cells, timeout=30000)
    # 3. generate in the worker, with progress
    started = time.time()
    page.click("#mag-editor-generate")
    page.wait_for_selector("#mag-editor-progress", state="visible", timeout=30000)
    page.wait_for_selector("#mag-editor-result", state="visible", timeout=600000)
    generated = time.time() - started
    summary = page.inner_text("#mag-result-summary")
    made = int(summary.split()[0])
    assert abs(made - cells) <= 0.1 * cells, summary
    assert "stanford-bunny.body.stl" in _uploads(server)
    assert page.get_attribute("#mag-download-bundle", "href").endswith("/download/stanford-bunny/bundle")
    _shot(page, "#magnetophoretic_editor", "editor-generated.png")
    # the figures now describe the generated design, the view shows its cells
    page.wait_for_function("() => document.getElementById('mag-figures-of').innerText.includes('generated design')",
                           timeout=30000)
    assert "stanford-bunny" in page.inner_text("#mag-figures-of")
    assert int(page.inner_text("#mag-figure-cells").split()[0]) == made
    assert "generated cells" in page.inner_text("#mag-view-title")
    assert not page.is_visible("#mag-legend-cells >> text=too close")
    assert _steps(page)["generate"] == "done" and _steps(page)["slice"] == "current"
    # coloured by the eraser's reach from inside: the legend and the figures say what the design found
    answers = [c["erase"] for c in server.get("/plugin/magnetophoretic/editor/job").json()["job"]["result"]["cells"]]
    assert len(answers) == made
    reached = sum(a is None for a in answers)
    assert "%d erasable from inside" % reached in page.inner_text("#mag-figure-cells")
    pixels = "() => { const c = document.querySelector('#mag-editor-view canvas');" \
             " const g = c.getContext('webgl2') || c.getContext('webgl'); const px = new Uint8Array(4 * c.width * c.height);" \
             " g.readPixels(0, 0, c.width, c.height, g.RGBA, g.UNSIGNED_BYTE, px); let n = 0;" \
             " for (let i = 0; i < px.length; i += 4) if (px[i] > px[i + 1] + 60 && px[i + 2] > px[i + 1] + 20) n++;" \
             " return n; }"  # magenta-ish pixels: cells the eraser cannot reach
    before = page.evaluate(pixels)
    page.click("#mag-colour-erase")
    page.wait_for_selector("#mag-legend-erasable", state="visible", timeout=10000)
    assert int(page.inner_text("#mag-legend-erasable")) == reached
    assert int(page.inner_text("#mag-legend-not-erasable")) == made - reached
    assert "eraser" in page.inner_text("#mag-legend-cells")
    if made - reached:
        page.wait_for_function("(n) => (%s)() > n + 50" % pixels, arg=before, timeout=10000)
    _shot(page, "#mag-workspace-top", "editor-erasable.png")
    page.click("#mag-colour-inject")
    page.wait_for_selector("#mag-legend-erasable", state="detached", timeout=10000)
    # 4. slice with CuraEngine: the G-code comes back processed; print it
    started = time.time()
    # slicing shows CuraEngine's progress and the time so far, and Cancel stops it
    page.click("#mag-editor-slice")
    page.wait_for_selector("#mag-editor-slice-cancel", state="visible", timeout=30000)
    assert page.is_disabled("#mag-editor-slice") and "under way" in page.get_attribute("#mag-editor-slice", "title")
    page.wait_for_function("() => / s so far$/.test(document.getElementById('mag-editor-slice-elapsed').innerText)",
                           timeout=60000)
    page.wait_for_function("() => parseInt(document.getElementById('mag-editor-slice-elapsed').innerText) > 0",
                           timeout=300000)
    _shot(page, "#mag-step-slice", "editor-slicing.png")
    page.click("#mag-editor-slice-cancel")
    page.wait_for_function("() => document.getElementById('mag-editor-slice-state').innerText === 'slicing cancelled'",
                           timeout=60000)
    assert page.is_enabled("#mag-editor-slice") and not os.path.exists(server.uploads("stanford-bunny.body.gcode"))
    started = time.time()
    page.click("#mag-editor-slice")
    page.wait_for_selector("#mag-editor-print", state="visible", timeout=900000)
    sliced = time.time() - started
    gcode = server.uploads("stanford-bunny.body.gcode")
    with open(gcode, "rb") as f:
        head = f.read(1 << 16)
    assert b";MAGNETOPHORETIC PROCESSED" in head
    # 5. the layer view shows when the printer stops to inject
    page.wait_for_selector("#mag-plan", state="visible", timeout=60000)
    page.fill("#mag-plan-layer", "20")
    page.dispatch_event("#mag-plan-layer", "input")
    text = page.inner_text("#mag-plan-text")
    assert text.startswith("After layer") and "injection stops" in text
    _shot(page, "#mag-plan", "editor-plan.png")
    # the view lights that stop's cells, its legend says how many
    stop = int(text.split(": ")[1].split()[0])
    page.wait_for_function("() => document.getElementById('mag-view-title').innerText.includes('injection stop')",
                           timeout=10000)
    assert page.is_visible("#mag-legend-plan-count") and int(page.inner_text("#mag-legend-plan-count")) == stop
    assert _steps(page)["slice"] == "done" and _steps(page)["print"] == "current"
    page.wait_for_function("() => !document.getElementById('mag-editor-print').disabled", timeout=60000)
    page.click("#mag-editor-print")
    server.wait(lambda: server.get("/api/job").json()["state"].startswith("Printing"), 60)
    job = server.get("/api/job").json()
    assert job["job"]["file"]["path"] == "stanford-bunny.body.gcode"
    server.post("/api/job", json={"command": "cancel"})
    server.wait(lambda: server.get("/api/job").json()["state"] == "Operational", 60)
    # 6. the Draw step on the design just generated: its cells in the view beside the model, the
    # few the downward magnet reaches (upward faces, nothing above them) and the rest out of reach
    page.select_option("#mag-draw-file", "stanford-bunny.body.gcode")
    _drawn(page, "checkerboard")
    counts = {s: int(page.inner_text("#mag-draw-count-" + s)) for s in ("dark", "light", "unreachable_dark",
                                                                         "unreachable")}
    assert sum(counts.values()) == made and 0 < counts["dark"] + counts["light"] < 0.2 * made, counts
    assert "faces away" in page.inner_text("#mag-draw-why")
    assert page.is_visible("#mag-legend-draw") and not page.is_visible("#mag-legend-cells")
    # too few cells for the picture: said before anything is drawn
    reach = counts["dark"] + counts["light"]
    assert page.is_visible("#mag-draw-too-few") == (reach < 49), (reach, page.inner_text("#mag-draw-too-few"))
    colours = _canvas_shows(page, lambda c: c["amber"] > 0.01 * c["total"])
    assert colours["amber"] > 0.01 * colours["total"], colours
    page.locator("#mag-editor-view").screenshot(path=os.path.join(ARTIFACTS, "editor-draw-bunny.png"))
    assert not page.errors, page.errors
    with open(os.path.join(ARTIFACTS, "editor-timings.txt"), "w") as f:
        f.write("bunny: %d preview cells, %d generated, generate %.1f s, slice+process %.1f s\n"
                % (cells, made, generated, sliced))


def _shot(page, selector, name):
    """A screenshot of one element of the steps, the sticky view above them let go for it (else
    the element scrolled into view lies under the view)."""
    page.evaluate("() => { document.getElementById('mag-workspace-top').style.position = 'static'; }")
    try:
        page.locator(selector).screenshot(path=os.path.join(ARTIFACTS, name))
    finally:
        page.evaluate("() => { document.getElementById('mag-workspace-top').style.position = ''; }")


def _steps(page):
    """{step: "done" | "current" | ""} as the stepper shows them."""
    return page.evaluate("() => Object.fromEntries(Array.from(document.querySelectorAll('#mag-stepper li'))"
                         ".map(li => [li.id.replace('mag-stepper-', ''), li.classList.contains('done') ? 'done' :"
                         " li.classList.contains('current') ? 'current' : '']))")


def _thumb(page, which):
    """(dark, light) pixel counts of a Draw thumbnail canvas."""
    return page.evaluate("""(id) => {
        const c = document.getElementById(id), px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let dark = 0, light = 0;
        for (let i = 0; i < px.length; i += 4) {
            if (px[i + 3] < 200) continue;
            const v = (px[i] + px[i + 1] + px[i + 2]) / 3;
            if (v < 80) dark++; else if (v > 200) light++;
        }
        return [dark, light];
    }""", "mag-draw-thumb-" + which)


def test_bad_model_and_out_of_bound_values_show_a_message(page, server, tmp_path):
    _open_tab(page)
    before = _uploads(server)
    junk = tmp_path / "broken.stl"
    junk.write_bytes(b"not a mesh\n" * 20)
    page.set_input_files("#mag-editor-upload", str(junk))
    page.click("#mag-editor-upload-button")
    page.wait_for_function("() => document.getElementById('mag-editor-model').value === 'broken.stl'", timeout=60000)
    page.wait_for_selector("#mag-editor-error", state="visible", timeout=60000)
    assert "broken.stl holds no triangles" in page.inner_text("#mag-editor-error")
    assert page.is_disabled("#mag-editor-generate")
    _shot(page, "#magnetophoretic_editor", "editor-bad-model.png")
    # a typed value outside the paper's bounds: the message names the field and its range
    page.select_option("#mag-editor-model", "stanford-bunny.obj")
    _figures_ready(page)
    _set(page, "depth", 7)
    page.wait_for_selector("#mag-param-depth-error", state="visible", timeout=30000)
    assert page.inner_text("#mag-param-depth-error") == "7 mm is out of range: 1–5 mm."
    assert page.is_disabled("#mag-editor-generate")
    assert "out of its range" in page.inner_text("#mag-editor-generate-why")
    _set(page, "depth", 4)
    page.wait_for_selector("#mag-param-depth-error", state="hidden", timeout=30000)
    assert _uploads(server) == before + ["broken.stl"] or _uploads(server) == sorted(before + ["broken.stl"])


def test_wrong_uploads_late_previews_and_disabled_buttons_say_why(page, server, tmp_path):
    """A picture, a text file or an empty file picked as a model: a sentence beside Upload, nothing
    sent, Generate still usable for the model picked; a value out of range typed while a preview is
    on its way keeps its message when that preview answers; Print, off while the printer is not
    connected, says so. The tab opens from the navbar (it folds into OctoPrint's overflow menu)."""
    import numpy as np
    import trimesh

    page.click("#mag-navbar")
    page.wait_for_selector("#magnetophoretic_editor", state="visible", timeout=30000)
    # the up axis guessed from each model: a box on its largest face, the same box turned so that
    # face looks down -Y, the bunny (a Y-up scan); the guess said beside the model
    box = trimesh.creation.box([40, 30, 10])
    box.export(str(tmp_path / "flatbox.stl"))
    box.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    box.export(str(tmp_path / "sidebox.stl"))
    for name in ("flatbox.stl", "sidebox.stl"):
        assert server.upload(str(tmp_path / name)).status_code == 201
    page.click("#mag-editor-model + button")  # refresh the list
    for name, up in (("flatbox.stl", "z"), ("sidebox.stl", "y"), ("stanford-bunny.obj", "y")):
        page.wait_for_selector("#mag-editor-model option[value='%s']" % name, state="attached", timeout=30000)
        page.select_option("#mag-editor-model", name)
        page.wait_for_function("(up) => { const n = document.getElementById('mag-editor-up-note');"
                               " return n.offsetParent !== null && n.innerText.indexOf('Up axis: ' + up) === 0; }",
                               arg=up.upper(), timeout=60000)
        assert page.input_value("#mag-param-up") == up, name
        time.sleep(0.6)  # the preview for the guessed side up is under way
        page.wait_for_function("() => !ko.dataFor(document.getElementById('magnetophoretic_editor')).busy()",
                               timeout=60000)
        _figures_ready(page)
        # the figures (and the view) are this model's, not the one before
        assert name in page.inner_text("#mag-figures-of"), (name, page.inner_text("#mag-figures-of"))
        if name == "sidebox.stl":
            page.wait_for_selector(".magnetophoretic-view-busy", state="hidden", timeout=60000)
            _shot(page, "#magnetophoretic_editor", "editor-up-guess.png")
            # the box stands on its largest face: 40 x 30 mm across, 10 mm high
            bounds = page.evaluate("() => ko.dataFor(document.getElementById('magnetophoretic_editor')).view.lastBounds")
            assert abs((bounds[1][2] - bounds[0][2]) - 10 * 60 / 40) < 0.5, bounds  # scaled to 60 mm
    # a model answering after the up axis changed (before that change's preview went out): the view
    # loads it again the new side up, not the answer for the side before
    page.select_option("#mag-editor-model", "sidebox.stl")
    page.wait_for_function("() => MagnetophoreticEditor.previewSettled()", timeout=60000)
    held = []
    page.route("**/plugin/magnetophoretic/editor/model", lambda route: held.append(route))
    try:
        _set(page, "model_size", 50)
        deadline = time.time() + 10
        while not held and time.time() < deadline:
            page.wait_for_timeout(20)
        assert held, "no model asked for"
        answer = held[0].fetch()  # the answer for the box on its side at 50 mm, kept back
        _set(page, "up", "z")
        held[0].fulfill(response=answer)  # it arrives within the next preview's 250 ms
        page.wait_for_timeout(100)
        for route in held[1:]:
            route.continue_()
    finally:
        page.unroute("**/plugin/magnetophoretic/editor/model")
    page.wait_for_function("() => MagnetophoreticEditor.previewSettled()", timeout=60000)
    vm = "ko.dataFor(document.getElementById('magnetophoretic_editor'))"
    shown = page.evaluate("() => { const m = %s.view.model.geometry; m.computeBoundingBox();"
                          " return [m.boundingBox.min.z, m.boundingBox.max.z]; }" % vm)
    assert abs((shown[1] - shown[0]) - 30 * 50 / 40) < 0.5, shown  # standing on its 40 x 10 side
    before = _uploads(server)
    page.select_option("#mag-editor-model", "stanford-bunny.obj")
    _figures_ready(page)
    shots = []
    for name, data, words in (("photo.png", b"\x89PNG\r\n\x1a\n" + b"0" * 64, "is not a model"),
                              ("notes.txt", b"hello\n", "is not a model"),
                              ("empty.stl", b"", "is empty")):
        path = tmp_path / name
        path.write_bytes(data)
        page.set_input_files("#mag-editor-upload", str(path))
        page.click("#mag-editor-upload-button")
        page.wait_for_selector("#mag-editor-upload-error", state="visible", timeout=10000)
        text = page.inner_text("#mag-editor-upload-error")
        assert text.startswith(name) and words in text and "undefined" not in text, text
        shots.append(name)
    # a model larger than the editor takes (setting editor.max_faces, lowered here) is refused
    # before it is sent, with the limit and where to change it
    try:
        server.post("/api/settings", json={"plugins": {"magnetophoretic": {"editor": {"max_faces": 1000}}}})
        page.evaluate("() => %s.loadParameters()" % vm)
        page.wait_for_function("() => %s.maxModelBytes === 200000" % vm, timeout=30000)
        big = tmp_path / "big.stl"
        big.write_bytes(b"\0" * 84 + b"\1" * 300000)
        page.set_input_files("#mag-editor-upload", str(big))
        page.click("#mag-editor-upload-button")
        page.wait_for_function("() => document.getElementById('mag-editor-upload-error').innerText.startsWith('big.stl')",
                               timeout=10000)
        text = page.inner_text("#mag-editor-upload-error")
        assert "larger than the editor takes (0.2 MB" in text and "Largest model" in text, text
    finally:
        server.post("/api/settings", json={"plugins": {"magnetophoretic": {"editor": {"max_faces": 3000000}}}})
        page.evaluate("() => %s.loadParameters()" % vm)
    page.wait_for_function("() => %s.maxModelBytes === 600000000" % vm, timeout=30000)
    _shot(page, ".magnetophoretic-upload", "editor-upload-error.png")
    assert _uploads(server) == before
    assert page.is_enabled("#mag-editor-generate"), page.inner_text("#mag-editor-generate-why")
    # the server's refusal (a model type OctoPrint does not take) reaches the same place in words
    page.evaluate("""() => {
        const vm = ko.dataFor(document.getElementById('magnetophoretic_editor'));
        const file = new File([new Uint8Array(8)], 'fake.exe');
        OctoPrint.files.upload('local', file).fail(function (xhr) {
            vm.uploadError(vm.requestError(xhr));
        });
    }""")
    page.wait_for_function("() => !!document.getElementById('mag-editor-upload-error').innerText", timeout=10000)
    assert "undefined" not in page.inner_text("#mag-editor-upload-error")
    # a late preview: a new size typed, then one out of range before the preview's answer comes
    page.fill("#mag-param-model_size", "55")
    page.press("#mag-param-model_size", "Tab")
    page.wait_for_function("() => ko.dataFor(document.getElementById('magnetophoretic_editor')).busy()",
                           timeout=10000)
    page.fill("#mag-param-model_size", "1000")
    page.press("#mag-param-model_size", "Tab")
    page.wait_for_function("() => !ko.dataFor(document.getElementById('magnetophoretic_editor')).busy()",
                           timeout=60000)
    time.sleep(1.0)  # whatever preview was on its way has answered
    assert page.is_visible("#mag-param-model_size-error") and "1000" in page.inner_text("#mag-param-model_size-error")
    assert page.is_disabled("#mag-editor-generate")
    _shot(page, "#mag-field-model_size", "editor-range-error.png")
    page.fill("#mag-param-model_size", "60")
    page.press("#mag-param-model_size", "Tab")
    page.wait_for_selector("#mag-param-model_size-error", state="hidden", timeout=30000)
    # Print's reason when the printer is not connected
    r = server.post("/api/connection", json={"command": "disconnect"})
    assert r.status_code == 204
    server.wait(lambda: server.get("/api/connection").json()["current"]["state"] in ("Closed", "Offline"), 30)
    page.wait_for_function("() => ko.dataFor(document.getElementById('magnetophoretic_editor')).printWhy() === "
                           "'The printer is not connected (Connection, left).'", timeout=30000)


def test_a_picture_drawn_on_the_panel(page, server, tmp_path):
    """The Draw step: the 40 mm panel printed from its G-code, a 7 x 7 checkerboard previewed on
    the 3D view (25 cells dark, the magnet's path), another picture, an uploaded one, then the
    drawing attached to the print and drawn on the Virtual Printer."""
    from conftest import ROOT
    from PIL import Image

    panel = os.path.join(ROOT, "samples", "panel40")
    server.command("fix_profile")
    server.connect()
    assert server.upload_design(os.path.join(panel, "panel.design.json"), overwrite=True).status_code == 200
    assert server.upload(os.path.join(panel, "panel.gcode"), name="panel.gcode").status_code == 201
    # the upload is kept; its processed copy is the file that is printed
    server.wait(lambda: "panel.mag.gcode" in server.get("/plugin/magnetophoretic/editor/processed").json()["files"],
                120)
    page.reload()
    _open_tab(page)
    page.wait_for_function("() => Array.from(document.querySelectorAll('#mag-draw-file option'))"
                           ".some(o => o.textContent === 'panel.mag.gcode')", timeout=60000)
    page.select_option("#mag-draw-file", "panel.mag.gcode")
    _drawn(page, "checkerboard")
    assert page.inner_text("#mag-draw-summary").startswith("25 of 49 cells turn dark; the magnet reaches 49."), \
        page.inner_text("#mag-draw-error")
    assert [page.inner_text("#mag-draw-count-" + s) for s in ("dark", "light", "unreachable_dark", "unreachable")] \
        == ["25", "24", "0", "0"]
    colours = _canvas_shows(page, lambda c: c["dark"] > 0.005 * c["total"])
    assert colours["dark"] > 0.005 * colours["total"] and colours["red"] == 0, colours
    page.locator("#mag-editor-view").screenshot(path=os.path.join(ARTIFACTS, "editor-draw-view.png"))
    # the picture beside the cells it becomes: the checkerboard over the cells' box, and the cells
    # as they will show (about half dark); enough cells for it, so no warning
    page.wait_for_selector("#mag-draw-thumbs", state="visible", timeout=10000)
    picture, cells_shown = _thumb(page, "picture"), _thumb(page, "cells")
    assert picture[0] > 0.3 * sum(picture) and picture[1] > 0.3 * sum(picture), picture
    assert cells_shown[0] > 0 and cells_shown[1] > 0, cells_shown
    assert not page.is_visible("#mag-draw-too-few")
    _shot(page, "#mag-draw", "editor-draw.png")
    # another picture: the letter
    page.select_option("#mag-draw-picture", "letter")
    _drawn(page, "letter")
    letter = int(page.inner_text("#mag-draw-count-dark"))
    assert 10 <= letter <= 30
    # a line of text, typed in
    page.select_option("#mag-draw-picture", "text")
    page.fill("#mag-draw-text", "HI")
    _drawn(page, "text:HI")
    assert 5 <= int(page.inner_text("#mag-draw-count-dark")) <= 30
    # two letters on 49 cells: too few to read, and said so
    assert page.is_visible("#mag-draw-too-few") and "2 letters" in page.inner_text("#mag-draw-too-few")
    # an uploaded picture, named with markup: all black, every cell dark; the name stays text
    black = tmp_path / "<img src=x onerror=alert(1)>.png"
    Image.new("L", (16, 16), 0).save(black)
    page.select_option("#mag-draw-picture", "upload")
    page.set_input_files("#mag-draw-upload", str(black))
    _drawn(page, "upload:" + black.name)
    assert page.inner_text("#mag-draw-count-dark") == "49"
    # a file that is not a picture: the reason, as text
    fake = tmp_path / "fake.png"
    fake.write_text("<b>not a picture</b>")
    page.set_input_files("#mag-draw-upload", str(fake))
    _drawn(page, "upload:fake.png")
    assert "cannot read the picture" in page.inner_text("#mag-draw-error")
    assert page.locator("#mag-draw-error b").count() == 0
    # back to the checkerboard, attached to the print: one file, selected
    page.select_option("#mag-draw-picture", "checkerboard")
    _drawn(page, "checkerboard")
    assert page.inner_text("#mag-draw-count-dark") == "25"
    page.click("#mag-draw-attach")
    page.wait_for_selector("#mag-draw-stored", state="visible", timeout=120000)
    assert page.inner_text("#mag-draw-stored") == "panel.mag.drawn.gcode"
    drawn = open(server.uploads("panel.mag.drawn.gcode"), "rb").read()
    printed = open(server.uploads("panel.mag.gcode"), "rb").read()
    # the print, then the drawing: the same bytes but the processed mark's seal, made anew for
    # the longer file (engine/mark.py)
    start, end = mark.span(printed)
    assert drawn[:start] == printed[:start] and drawn[end:len(printed)] == printed[end:]
    assert mark.sealed(server.uploads("panel.mag.drawn.gcode")) and drawn[start:end] != printed[start:end]
    assert drawn.count(b";MAGNETOPHORETIC PIXEL") == 25
    server.wait(lambda: (server.get("/api/job").json()["job"]["file"] or {}).get("path") == "panel.mag.drawn.gcode", 30)
    # draw now: the drawing alone, started on the printer
    page.wait_for_function("() => !document.getElementById('mag-draw-now').disabled", timeout=60000)
    page.click("#mag-draw-now")
    # it asks first: part on the bed, magnet fitted, bed clear; Cancel starts nothing
    page.wait_for_selector("#mag-draw-confirm", state="visible", timeout=10000)
    assert "magnet is fitted" in page.inner_text("#mag-draw-confirm")
    page.screenshot(path=os.path.join(ARTIFACTS, "editor-draw-confirm.png"))
    page.click("#mag-draw-confirm .modal-footer .btn:not(.btn-success)")
    page.wait_for_selector("#mag-draw-confirm", state="hidden", timeout=10000)
    time.sleep(1.0)
    assert not server.get("/api/job").json()["state"].startswith("Printing")
    page.click("#mag-draw-now")
    page.wait_for_selector("#mag-draw-confirm", state="visible", timeout=10000)
    page.click("#mag-draw-confirm-start")
    server.wait(lambda: server.get("/api/job").json()["state"].startswith("Printing"), 120)
    assert server.get("/api/job").json()["job"]["file"]["path"] == "panel.mag.draw.gcode"
    server.post("/api/job", json={"command": "cancel"})
    server.wait(lambda: server.get("/api/job").json()["state"] == "Operational", 60)
    assert not page.errors, page.errors


def test_the_editor_keeps_its_state_over_a_reload_with_undo_and_defaults(page, server):
    """The model, the parameters and the name come back after a reload (kept on the server for
    this user); parameter changes undo and redo; Defaults puts every parameter back; what the
    state route is given is checked (a path outside the uploads, a value out of bounds, a huge name)."""
    page.click("#mag-navbar")
    page.wait_for_selector("#magnetophoretic_editor", state="visible", timeout=30000)
    page.select_option("#mag-editor-model", "stanford-bunny.obj")
    _figures_ready(page)
    depth = page.input_value("#mag-param-depth")
    _set(page, "cell_size", 5)
    _set(page, "depth", 3)
    page.click("#mag-editor-undo")
    assert page.input_value("#mag-param-depth") == depth and page.input_value("#mag-param-cell_size") == "5"
    page.click("#mag-editor-redo")
    assert page.input_value("#mag-param-depth") == "3"
    page.fill("#mag-editor-name", "bun5")
    page.press("#mag-editor-name", "Tab")
    server.wait(lambda: server.get("/plugin/magnetophoretic/editor/session").json().get("name") == "bun5", 10)
    kept = server.get("/plugin/magnetophoretic/editor/session").json()
    assert kept["model"] == "stanford-bunny.obj" and kept["params"]["cell_size"] == 5 and kept["params"]["depth"] == 3
    page.reload(wait_until="domcontentloaded")
    page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
    page.click("#mag-navbar")
    page.wait_for_function("() => document.getElementById('mag-editor-model').value === 'stanford-bunny.obj'"
                           " && document.getElementById('mag-param-cell_size').value === '5'", timeout=60000)
    assert page.input_value("#mag-param-depth") == "3" and page.input_value("#mag-editor-name") == "bun5"
    _figures_ready(page)
    _shot(page, "#magnetophoretic_editor", "editor-after-reload.png")
    page.click("#mag-editor-reset")
    assert page.input_value("#mag-param-depth") == depth and page.input_value("#mag-param-cell_size") != "5"
    assert page.is_enabled("#mag-editor-undo")
    page.click("#mag-editor-reset-view")
    # a stored design opens again in the editor: its model and its parameters (the bunny's
    # design from the first test: 4 mm hexagons); Undo gives back what was there
    before = page.input_value("#mag-param-cell_size")
    _set(page, "cell_size", 5.5)
    page.wait_for_function("() => Array.from(document.querySelectorAll('#mag-editor-open-design option'))"
                           ".some(o => o.value === 'stanford-bunny')", timeout=30000)
    page.select_option("#mag-editor-open-design", "stanford-bunny")
    page.click("#mag-editor-open")
    page.wait_for_selector("#mag-editor-opened", state="visible", timeout=30000)
    assert page.input_value("#mag-param-cell_size") == "4" and page.input_value("#mag-param-shape") == "hexagon"
    assert page.input_value("#mag-editor-name") == "stanford-bunny"
    assert "Opened stanford-bunny" in page.inner_text("#mag-editor-opened")
    page.click("#mag-editor-undo")
    assert page.input_value("#mag-param-cell_size") == "5.5"
    # and from the settings' table of designs
    open_settings(page)
    page.click("#mag-open-in-editor-stanford-bunny")
    page.wait_for_selector("#settings_dialog", state="hidden", timeout=30000)
    page.wait_for_function("() => document.getElementById('mag-param-cell_size').value === '4'", timeout=30000)
    assert page.is_visible("#magnetophoretic_editor")
    _set(page, "cell_size", before)
    # the route checks what it keeps
    put = lambda body: server.session_put(body)  # noqa: E731
    for body in ({"model": "../../config.yaml"}, {"params": {"depth": 99}}, {"params": {"cell_size": float("nan")}},
                 {"name": "<b>x</b>/.."}):
        r = put(body)
        assert r.status_code == 400, (body, r.text)
        assert server.basedir not in r.json()["error"]
    r = put({"name": "x" * 20000})  # a name is cut to a plain name's length
    assert r.status_code == 200 and len(r.json()["name"]) <= 64
    assert put({"model": "stanford-bunny.obj", "params": {"depth": 4}}).status_code == 200


def _stroke(page, points):
    """A left-button drag through canvas pixels `points` ([[x, y]]) on the 3D view."""
    box = page.evaluate("() => { const r = document.querySelector('#mag-editor-view canvas').getBoundingClientRect();"
                        " return [r.left, r.top]; }")
    page.mouse.move(box[0] + points[0][0], box[1] + points[0][1])
    page.mouse.down()
    for x, y in points[1:]:
        page.mouse.move(box[0] + x, box[1] + y, steps=4)
    page.mouse.up()


def _region_counts(page):
    return page.evaluate("() => [0, 1, 2].map(n => document.getElementById('mag-region-count-' + n).textContent)")


def _preview_settled(page, before, timeout=30000):
    """Wait until the preview answers for what changed since `before` (the region counts)."""
    page.wait_for_function("(b) => JSON.stringify([0, 1, 2].map(n => document.getElementById('mag-region-count-' + n)"
                           ".textContent)) !== JSON.stringify(b) && !document.querySelector('.magnetophoretic-view-busy')"
                           ".offsetParent", arg=before, timeout=timeout)


def _previewed(page, shown, timeout=30000):
    """Wait for a preview after the `shown`-th (the view's note counts them) and nothing on its way."""
    page.wait_for_function("(n) => document.getElementById('mag-view-note').getAttribute('data-previews') !== n &&"
                           " !document.querySelector('.magnetophoretic-view-busy').offsetParent", arg=shown,
                           timeout=timeout)
    page.wait_for_timeout(400)  # (a change made meanwhile would be scheduled by now)
    page.wait_for_function("() => !document.querySelector('.magnetophoretic-view-busy').offsetParent", timeout=timeout)


def painted_outline(page):
    return page.evaluate("() => ko.dataFor(document.getElementById('mag-outline')).outlinePoints()")


def test_painted_regions_on_the_bunny(page, server):
    """A brush stroke and a lasso over the bunny's head paint region 1, which gets 3 mm circles; a
    lasso round its base paints region 2, set to no cells; undo gives the preview before back, redo again; a
    reload keeps the painting; an own outline (houndstooth) brushed on the back; the generated
    design has each region's cells where they were painted."""
    import io
    import json
    import zipfile

    if "stanford-bunny.obj" not in _uploads(server):  # (this test alone)
        server.upload(BUNNY)
        page.reload(wait_until="domcontentloaded")
        page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
    page.click("#mag-navbar")
    page.wait_for_selector("#magnetophoretic_editor", state="visible", timeout=30000)
    page.wait_for_function("() => Array.from(document.querySelectorAll('#mag-editor-model option'))"
                           ".some(o => o.value === 'stanford-bunny.obj')", timeout=30000)
    page.select_option("#mag-editor-model", "stanford-bunny.obj")
    _set(page, "up", "y")
    _set(page, "model_size", 60)
    _set(page, "cell_size", 4)
    _figures_ready(page)
    # (the bunny at this size on show: a model still loading would frame the view afresh under the strokes)
    page.wait_for_function("() => MagnetophoreticEditor.previewSettled()", timeout=60000)
    page.click("#mag-editor-reset-view")
    # where the head and the base are on the screen: the model's top and bottom points, projected
    spots = page.evaluate("""() => {
        const p = MagnetophoreticEditor.painter, pos = [];
        for (let f = 0; f < p.faces; f++) for (let k = 0; k < 3; k++) pos.push(p.corner(f, k));
        // the bunny (Y up, 60 mm) looks towards -X: its head is the part beyond x = -18 mm, 30-48 mm up
        const head = pos.filter(q => q[0] < -18 && q[2] > 30 && q[2] < 48), zlo = pos.reduce((m, q) => Math.min(m, q[2]), 1e9);
        const c = [0, 1, 2].map(k => head.reduce((s, q) => s + q[k], 0) / head.length), at = p.screenOf(c);
        const base = pos.filter(q => q[2] < zlo + 4).map(q => p.screenOf(q));
        const lo = (k) => base.reduce((m, q) => Math.min(m, q[k]), 1e9), hi = (k) => base.reduce((m, q) => Math.max(m, q[k]), -1e9);
        const back = pos.filter(q => q[0] > 8 && q[2] > 28 && q[2] < 42);
        const cb = [0, 1, 2].map(k => back.reduce((s, q) => s + q[k], 0) / back.length), bt = p.screenOf(cb);
        return {head: [-24, -12, 0, 12, 24].map(dx => [at[0] + dx, at[1] + dx / 3]), centre: c,
                back: [-40, -20, 0, 20, 40].map(dy => [bt[0] + dy / 4, bt[1] + dy]), backCentre: cb,
                base: [lo(0) - 12, lo(1) - 12, hi(0) + 12, hi(1) + 12]};
    }""")
    page.click("#mag-tool-brush")
    page.select_option("#mag-paint-region", "1")
    page.fill("#mag-brush-radius", "7")
    page.press("#mag-brush-radius", "Tab")
    before = _region_counts(page)
    _stroke(page, spots["head"])
    started = time.time()  # the stroke ended: how long until the preview shows its cells
    page.wait_for_selector("#mag-regions", state="visible", timeout=10000)
    _preview_settled(page, before)
    stroke_latency = time.time() - started
    painted = page.evaluate("() => MagnetophoreticEditor.painter.paint()")
    assert painted and painted["faces"] > 50000 and len(painted["codes"]) > 100
    assert int(page.inner_text("#mag-region-count-1")) > 0
    # the lasso round the head's middle adds to the region (what the camera sees of it: not the
    # flank below the head, which the head hides)
    page.click("#mag-tool-lasso")
    (hx, hy), before = spots["head"][2], _region_counts(page)
    _stroke(page, [[hx - 30, hy - 25], [hx + 30, hy - 25], [hx + 30, hy + 25], [hx - 30, hy + 25], [hx - 30, hy - 24]])
    _previewed(page, page.get_attribute("#mag-view-note", "data-previews"))
    lassoed = page.evaluate("() => MagnetophoreticEditor.painter.paint()")
    assert len(lassoed["codes"]) > len(painted["codes"])
    page.click("#mag-tool-brush")
    page.fill("#mag-region-name-1", "head")
    page.press("#mag-region-name-1", "Tab")
    shown = page.get_attribute("#mag-view-note", "data-previews")
    page.select_option("#mag-region-shape-1", "circle")  # (3 mm circles open 3 mm: the needle fits them all)
    _previewed(page, shown)
    before = _region_counts(page)
    page.fill("#mag-region-size-1", "3")
    page.press("#mag-region-size-1", "Tab")
    _preview_settled(page, before)
    head_cells = int(page.inner_text("#mag-region-count-1"))
    assert head_cells >= 10
    # the lasso round the base (through: the base faces away from the camera), no cells there
    page.click("#mag-tool-lasso")
    page.check("#mag-lasso-through")
    page.select_option("#mag-paint-region", "2")
    x0, y0, x1, y1 = spots["base"]
    before = _region_counts(page)
    _stroke(page, [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0 + 1]])
    _preview_settled(page, before)
    with_base = _region_counts(page)
    assert int(with_base[2]) > 0
    page.uncheck("#mag-region-cells-2")
    _preview_settled(page, with_base)
    no_base = _region_counts(page)
    assert no_base[2] == "0" and int(no_base[1]) == head_cells
    page.screenshot(path=os.path.join(ARTIFACTS, "editor-painted.png"))
    # undo: the base's cells back; redo: gone again
    page.click("#mag-editor-undo")
    assert page.is_checked("#mag-region-cells-2")
    _preview_settled(page, no_base)
    assert _region_counts(page) == with_base
    page.click("#mag-editor-redo")
    _preview_settled(page, with_base)
    assert _region_counts(page) == no_base
    # an own outline (the shipped houndstooth) for region 3, brushed on the back
    page.set_input_files("#mag-outline-file", os.path.join(ROOT, "samples", "outlines", "houndstooth.svg"))
    page.click("#mag-outline-use")
    page.wait_for_selector("#mag-outline-drawing", state="visible", timeout=30000)
    assert page.inner_text("#mag-outline-name") == "houndstooth.svg"
    page.select_option("#mag-region-shape-3", "outline")
    shown = page.get_attribute("#mag-view-note", "data-previews")
    page.fill("#mag-region-size-3", "8")
    page.press("#mag-region-size-3", "Tab")
    _previewed(page, shown)  # (a preview still on its way during the stroke would show a part of it)
    page.click("#mag-tool-brush")
    page.select_option("#mag-paint-region", "3")
    page.fill("#mag-brush-radius", "11")
    page.press("#mag-brush-radius", "Tab")
    before = page.evaluate("() => document.getElementById('mag-region-count-3').textContent")
    _stroke(page, spots["back"])
    try:
        page.wait_for_function("(b) => { const t = document.getElementById('mag-region-count-3').textContent;"
                               " return t !== b && t !== '' && !document.querySelector('.magnetophoretic-view-busy')"
                               ".offsetParent; }", arg=before, timeout=30000)
    except Exception as exc:  # say what the editor shows instead
        page.screenshot(path=os.path.join(ARTIFACTS, "editor-painted-failed.png"))
        raise AssertionError("region 3: %r, error %r, page errors %s" % (
            page.inner_text("#mag-region-count-3"), page.inner_text("#mag-editor-error"), page.errors)) from exc
    if int(page.inner_text("#mag-region-count-3")) < 2:
        page.screenshot(path=os.path.join(ARTIFACTS, "editor-painted-failed.png"))
        raise AssertionError("region 3 has %s cells: %s" % (page.inner_text("#mag-region-count-3"),
                                                           page.inner_text("#mag-editor-error")))
    page.click("#mag-tool-turn")
    page.wait_for_timeout(300)
    _shot(page, "#mag-editor-view", "editor-painted-bunny.png")
    no_base = _region_counts(page)
    painted = page.evaluate("() => MagnetophoreticEditor.painter.paint()")
    # a reload keeps the painting and the regions' settings (kept on the server for this user)
    def kept():  # the last stroke and setting are on the server (the editor saves 0.8 s after a change)
        state = server.get("/plugin/magnetophoretic/editor/session").json()
        return state.get("paint") == painted and any(r.get("shape") == "outline" for r in
                                                     state.get("params", {}).get("regions") or ())

    server.wait(kept, 15)
    page.reload(wait_until="domcontentloaded")
    page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
    page.click("#mag-navbar")
    page.wait_for_function("() => document.getElementById('mag-region-count-1') &&"
                           " document.getElementById('mag-region-count-1').textContent !== ''", timeout=90000)
    page.wait_for_function("() => !document.querySelector('.magnetophoretic-view-busy').offsetParent", timeout=60000)
    assert _region_counts(page) == no_base
    assert page.input_value("#mag-region-name-1") == "head" and page.input_value("#mag-region-size-1") == "3"
    assert page.input_value("#mag-region-shape-3") == "outline" and page.is_visible("#mag-outline-drawing")
    assert page.evaluate("() => MagnetophoreticEditor.painter.paint()") == painted
    # the eraser's access opening picked on the model: in the back, where the houndstooths are
    page.click("#mag-tool-opening")
    # (the reloaded view frames the model afresh: the back's place on the screen is found again,
    # once the model under it answers a ray)
    page.wait_for_function("() => MagnetophoreticEditor.previewSettled()", timeout=60000)
    page.click("#mag-editor-reset-view")
    at = page.wait_for_function("""(c) => { const p = MagnetophoreticEditor.painter, s = p.faces && p.screenOf(c);
        return s && p.hitFace(s[0], s[1]) ? s : null; }""", arg=spots["backCentre"], timeout=30000).json_value()
    box = page.evaluate("() => { const r = document.querySelector('#mag-editor-view canvas').getBoundingClientRect();"
                        " return [r.left, r.top]; }")
    page.mouse.click(box[0] + at[0], box[1] + at[1])
    page.wait_for_selector("#mag-opening-picked", state="visible", timeout=10000)
    picked = page.evaluate("() => ko.dataFor(document.getElementById('mag-outline')).accessAt()")
    assert np.linalg.norm(np.array(picked) - spots["backCentre"]) < 15.0
    page.click("#mag-tool-turn")
    # the design: each cell in its region, the head's smaller, none on the base
    page.fill("#mag-editor-name", "painted-bunny")
    page.press("#mag-editor-name", "Tab")
    page.click("#mag-editor-generate")
    page.wait_for_selector("#mag-editor-result", state="visible", timeout=600000)
    r = server.get("/plugin/magnetophoretic/editor/download/painted-bunny/bundle")
    assert r.status_code == 200
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:
        data = json.loads(z.read(next(n for n in z.namelist() if n.endswith(".design.json"))))
    record = data["parameters"]
    found = {f["region"]: f["cells"] for f in record["regions_found"]}
    assert found[2] == 0 and found[1] >= 0.7 * head_cells and found[0] > 100 and found[3] >= 2, found
    assert [tuple(q) for q in record["outline"]] == [tuple(q) for q in painted_outline(page)]
    # the opening went in where it was picked: its axis passes through that point (the body's frame)
    assert record["access_at"] == picked and record["opening"] is not None
    start, axis = np.array(record["opening"]["start"]), np.array(record["opening"]["axis"])
    at = np.array(picked) + np.array(record["placed_shift"]) - start
    assert np.linalg.norm(at - (at @ axis) * axis) < 1.5, record["opening"]
    regions = record["cell_regions"]
    volumes = {0: [], 1: [], 3: []}
    for cell in data["cells"]:
        volumes[regions[cell["id"]]].append(cell["volume"])
    assert max(volumes[1]) < min(volumes[0]) or np.median(volumes[1]) < 0.7 * np.median(volumes[0])
    # the head's cells are on the head (within the brush's reach of the stroke), the base has none
    centres = np.array([c["centre"] for c in data["cells"]]) - np.array(record["placed_shift"])  # the model's frame
    assert np.all(np.linalg.norm(centres[np.array(regions) == 1] - spots["centre"], axis=1) < 25.0)
    assert np.all(np.linalg.norm(centres[np.array(regions) == 3] - spots["backCentre"], axis=1) < 30.0)
    assert np.median(volumes[3]) > np.median(volumes[0])  # 8 mm houndstooths, 4 mm hexagons
    page.wait_for_timeout(300)
    _shot(page, "#mag-editor-view", "editor-painted-bunny-design.png")
    assert centres[:, 2].min() > 3.0
    with open(os.path.join(ARTIFACTS, "painted-bunny.json"), "w") as handle:
        json.dump({"stroke_to_preview_s": round(stroke_latency, 2), "regions": record["regions_found"]}, handle)
