"""Hostile users and files against a real `octoprint serve`: designs replaced or shadowed, broken
and oversized bundles, uploads from the first moment the server answers. Each is refused with a
reason and the right status, shows no disk path, and the server keeps serving."""

import io
import json
import os
import time
import zipfile

import pytest
import requests

from octoserver import USER_KEY, Server


def _bundle(design_json, **changes):
    """{file name: bytes} of a bundle, its record changed by `changes` (record keys)."""
    folder = os.path.dirname(design_json)
    files = {}
    for name in os.listdir(folder):
        with open(os.path.join(folder, name), "rb") as f:
            files[name] = f.read()
    name = [n for n in files if n.endswith(".design.json")][0]
    record = json.loads(files[name])
    record.update(changes)
    files[name] = json.dumps(record).encode()
    return files


def _peak_rss_mb(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


@pytest.fixture(scope="module")
def owned(panel_factory):
    return panel_factory(name="owned", width=14.0, height=14.0, shape="square", size=4.0, gap=1.0, depth=1.6,
                         screen=0.6, margin=1.5)


def test_a_design_is_replaced_only_explicitly_and_by_its_owner(server, owned):
    r = server.upload_design(owned, key=USER_KEY)  # "maker", of the users group, stores it
    assert r.status_code == 200, r.text
    assert r.json()["design"] == "owned"
    r = server.upload_design(owned, key=USER_KEY)
    assert r.status_code == 409 and "replace it explicitly" in r.text
    r = server.upload_design(owned, key=USER_KEY, overwrite=True)
    assert r.status_code == 200, r.text
    # another user of the users group may not replace it; an admin may
    designs = server.get("/plugin/magnetophoretic/designs").json()["designs"]
    assert [d["owner"] for d in designs if d["id"] == "owned"] == ["maker"]
    r = server.upload_design(owned, overwrite=True)  # the admin
    assert r.status_code == 200, r.text


def test_a_design_with_another_designs_body_file_is_refused(server, owned):
    assert server.upload_design(owned, overwrite=True).status_code == 200
    files = _bundle(owned, name="shadow", cells_file="shadow.cells.3mf")
    files["shadow.cells.3mf"] = files.pop("owned.cells.3mf")
    r = server.upload_design(files)
    assert r.status_code == 409 and "owned.body.stl" in r.text, r.text
    ids = [d["id"] for d in server.get("/plugin/magnetophoretic/designs").json()["designs"]]
    assert "shadow" not in ids


@pytest.mark.parametrize("changes,word", [
    ({"name": "owned\nM104 S300\nG28"}, "name"),
    ({"name": "../../../config"}, "name"),
    ({"body_file": "../../users.yaml.stl"}, "body_file"),
    ({"dump": {"min": [float("nan"), 0, 0], "max": [1, 1, 1]}}, "dump"),
    ({"dump": "<script>alert(1)</script>"}, "dump"),
    ({"cells": [{"id": 0, "centre": [1e6, 0, 0], "volume": 1.0}]}, "cells"),
], ids=["name with G-code lines", "name that climbs", "body file that climbs", "NaN tray", "markup tray",
        "cell off the body"])
def test_hostile_bundles_are_refused_with_the_field_and_no_path(server, owned, changes, word):
    before = sorted(os.listdir(os.path.join(server.basedir, "data", "magnetophoretic", "designs")))
    r = server.upload_design(_bundle(owned, **changes))
    assert r.status_code == 400, r.text
    message = r.text
    assert word in message and server.basedir not in message and "/tmp" not in message, message
    after = sorted(os.listdir(os.path.join(server.basedir, "data", "magnetophoretic", "designs")))
    assert after == before  # nothing stored, no temporary folder left


def test_zip_members_that_climb_folders_stay_inside(server, owned):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in _bundle(owned).items():
            z.writestr("../../" + name, data)
        z.writestr("../../../evil.design.json.py", b"print('x')")
    r = server.upload_design({"owned.zip": buf.getvalue()}, overwrite=True)
    assert r.status_code == 200, r.text
    assert not os.path.exists(os.path.join(server.basedir, "evil.design.json.py"))
    assert not any(n.startswith("evil") for n in os.listdir(os.path.join(server.basedir, "data")))


def test_a_bundle_that_inflates_to_a_gigabyte_leaves_the_server_flat(server, owned):
    """A small zip whose cells file holds a model that unpacks to about a gigabyte: read in a worker
    child with limits, refused, and the server's own peak memory does not move."""
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        with z.open("3D/3dmodel.model", "w", force_zip64=True) as f:
            f.write(b'<model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources>'
                    b'<object id="1" name="cell-0"><mesh><vertices>')
            chunk = b'<vertex x="1" y="1" z="1"/>' * 40000
            for _ in range(1000):  # ~1.1 GB of XML
                f.write(chunk)
            f.write(b"</vertices><triangles/></mesh></object></resources><build/></model>")
    files = _bundle(owned)
    files["owned.cells.3mf"] = inner.getvalue()
    outer = io.BytesIO()
    with zipfile.ZipFile(outer, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
    assert len(outer.getvalue()) < 4 << 20
    server.get("/api/version")
    before = _peak_rss_mb(server.proc.pid)
    t0 = time.time()
    r = server.upload_design({"bomb.zip": outer.getvalue()}, overwrite=True, timeout=600)
    took = time.time() - t0
    after = _peak_rss_mb(server.proc.pid)
    print("hostile bundle: server peak RSS %.0f -> %.0f MB, refused in %.1f s" % (before, after, took))
    assert r.status_code == 400 and "unpacks to more than" in r.text, r.text
    assert after - before < 40
    assert server.get("/api/version").status_code == 200


@pytest.mark.server  # its own server, started cold
def test_uploads_from_the_first_moment_are_processed_never_refused(tmp_path_factory, panel_factory, curaengine):
    """A client that waits for a rebooting printer's server uploads as soon as /api/version
    answers: over three starts, the design and a burst of its G-code files at once meet no 500,
    and every G-code file is processed. What an interrupted run left in the plugin's folder is
    gone after the start."""
    import concurrent.futures

    from geometry.bundle import load_design

    design = panel_factory(name="early", width=14.0, height=14.0, shape="square", size=4.0, gap=1.0, depth=1.6,
                           screen=0.6, margin=1.5)
    d = load_design(design)
    gcode = curaengine.slice_models([os.path.join(d.folder, d.body_file)],
                                    str(tmp_path_factory.mktemp("gcode") / "early.gcode"), speed_print=120)
    srv = Server(tmp_path_factory.mktemp("octoprint-start"))
    srv.write_config()
    data = os.path.join(srv.basedir, "data", "magnetophoretic")
    statuses = []
    try:
        for start in range(3):
            if start:  # leftovers of a run the power cut short
                for name in ("upload-abc.gcode", "process-abc.gcode", "engine-123.log", "check-7.log"):
                    open(os.path.join(data, name), "w").close()
                os.makedirs(os.path.join(data, "designs", ".upload-abc"))
            srv.launch()
            deadline = time.time() + 120
            while time.time() < deadline:
                try:
                    if srv.get("/api/version").status_code == 200:
                        break
                except requests.RequestException:
                    pass
                time.sleep(0.05)
            # the design and, at once, its G-code files: while the plugin may still be starting up
            stored = srv.upload_design(design).status_code
            names = ["early-%d-%d.gcode" % (start, k) for k in range(4)]
            with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
                codes = list(pool.map(lambda n: srv.upload(gcode, name=n).status_code, names))
            statuses.append((stored, codes))
            assert stored in (200, 409) and codes == [201] * 4, (start, statuses)
            # two engine slots: the uploads beyond them are stored at once and processed right after
            for name in names:
                srv.wait(lambda: os.path.isfile(srv.uploads(name.replace(".gcode", ".mag.gcode"))), 120)
            if start:
                left = [n for n in os.listdir(data) if n.endswith((".log", ".gcode"))]
                assert not left and not os.path.exists(os.path.join(data, "designs", ".upload-abc")), left
            # OctoPrint's own analyses done before the stop: OctoPrint 1.11 answers 500 to an upload
            # that comes while it aborts a pending analysis left from the last run (AttributeError in
            # GcodeAnalysisQueue._do_abort), whatever the plugin does
            for name in names + [n.replace(".gcode", ".mag.gcode") for n in names]:
                srv.wait(lambda: "gcodeAnalysis" in srv.get("/api/files/local/" + name).json(), 60)
            srv.stop()
    finally:
        srv.stop()
    assert statuses[0][0] == 200 and all(s[0] == 409 for s in statuses[1:])


def _hit(url, key, kind, i):
    """One request of the load (in its own process, so the measuring thread never waits for the
    load's interpreter): (status code, seconds it took)."""
    headers = {"X-Api-Key": key}
    t0 = time.time()
    if kind == "preview":
        code = requests.post(url + "/plugin/magnetophoretic/editor/preview", headers=headers, timeout=300,
                             json={"path": "ball.stl", "params": {"model_size": 30 + i % 3}}).status_code
    else:
        code = requests.post(url + "/api/plugin/magnetophoretic", headers=headers, timeout=300,
                             json={"command": "process", "path": "busy.gcode", "design": "panel"}).status_code
    return code, time.time() - t0


def test_twenty_requests_at_once_do_not_freeze_the_server(server, tmp_path):
    """20 requests at once, 10 previews and 10 processing requests: the preview and the engine
    slots answer the surplus at once (429), and meanwhile the UI's job API and a cancel answer
    while the work goes on: each in well under the time one piece of work takes (a request that
    waited for the work would take at least that long), and within 3 s on a loaded 2-core host."""
    import concurrent.futures
    import multiprocessing

    import trimesh

    model = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=4, radius=15.0).export(str(model))
    assert server.upload(model).status_code == 201
    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    assert server.upload_design(os.path.join(sample, "panel.design.json"), overwrite=True).status_code == 200
    assert server.upload(os.path.join(sample, "panel.gcode"), name="busy.gcode").status_code == 201

    slowest = {"job": 0.0, "cancel": 0.0}
    kinds = ["preview"] * 10 + ["process"] * 10
    with concurrent.futures.ProcessPoolExecutor(max_workers=20, mp_context=multiprocessing.get_context("fork")) as pool:
        futures = [pool.submit(_hit, server.url, server.api_key, kind, i) for i, kind in enumerate(kinds)]
        while not all(f.done() for f in futures):
            t0 = time.time()
            assert server.get("/api/job").status_code == 200
            slowest["job"] = max(slowest["job"], time.time() - t0)
            t0 = time.time()
            assert server.post("/plugin/magnetophoretic/editor/cancel").status_code == 409  # nothing to cancel
            slowest["cancel"] = max(slowest["cancel"], time.time() - t0)
            time.sleep(0.05)
        results = [f.result() for f in futures]
    codes = [code for code, _ in results]
    work = min(seconds for code, seconds in results if code == 200)  # the quickest piece of real work
    print("20 at once: previews %s, processing %s; slowest /api/job %.2f s, cancel %.2f s; quickest work %.2f s"
          % (sorted(codes[:10]), sorted(codes[10:]), slowest["job"], slowest["cancel"], work))
    assert set(codes[:10]) <= {200, 429} and 200 in codes[:10] and 429 in codes[:10]
    assert set(codes[10:]) <= {200, 429} and 200 in codes[10:] and 429 in codes[10:]
    for what in ("job", "cancel"):
        assert slowest[what] < min(0.6 * work, 3.0), (what, slowest[what], work)


def test_needle_lines_in_a_foreign_file_do_not_move_the_needle_state(server, tmp_path):
    """`@magnetophoretic needle_down` is what the blocks of a processed file say; the same line in
    any other printed file (or typed in the terminal) must not put the plugin's state out of step."""
    evil = tmp_path / "evil.gcode"
    evil.write_text("G28\n@magnetophoretic needle_down\nG1 X10 Y10 F3000\nM400\n")
    server.connect()
    assert server.upload(evil, select=True, print_=True).status_code == 201
    server.wait(lambda: server.get("/api/job").json()["state"] == "Operational", 60)
    r = server.post("/api/printer/command", json={"commands": ["@magnetophoretic needle_down"]})
    assert r.status_code == 204
    time.sleep(1.0)
    assert server.get("/api/plugin/magnetophoretic").json()["needle_down"] is False


@pytest.mark.parametrize("settings,word", [
    ({"output": {"folder": "../../etc"}}, "output.folder"),
    ({"output": {"folder": "/tmp"}}, "output.folder"),
    ({"slicer": {"curaengine": "rm -rf /"}}, "slicer.curaengine"),
    ({"slicer": {"curaengine": "/etc/passwd"}}, "slicer.curaengine"),
    ({"processing": {"memory_mb": 10}}, "processing.memory_mb"),
    ({"brush": {"x": "NaN"}}, "brush.x"),
    ({"injector": {"fork_down": 7}}, "injector.fork_down"),
])
def test_bad_plugin_settings_are_refused(server, settings, word):
    r = server.command("validate_settings", settings=settings)
    assert r.status_code == 200 and r.json()["ok"] is False, r.text
    assert word in r.json()["errors"][0]
    # the settings page gets it in words: the setting's label, not its key, and which field it is
    problem = r.json()["problems"][0]
    assert word in problem["keys"] and word not in problem["message"] and "\u201c" in problem["message"]


def test_an_editor_child_over_its_memory_limit_fails_alone(server, tmp_path):
    """With editor.memory_mb at its floor the preview child cannot load even a small model: the
    request fails with a message, the server keeps serving, and a normal limit works again."""
    import trimesh

    model = tmp_path / "lump.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=12.0).export(str(model))
    assert server.upload(model).status_code == 201

    def limit(mb):
        r = server.post("/api/settings", json={"plugins": {"magnetophoretic": {"editor": {"memory_mb": mb}}}})
        assert r.status_code == 200

    try:
        limit(256)
        # the running preview child keeps its old limit: end it, so the next request starts one anew
        _kill_preview(server)
        r = server.post("/plugin/magnetophoretic/editor/model", json={"path": "lump.stl", "params": {}})
        assert r.status_code in (400, 503) and r.json()["ok"] is False, r.text
        assert server.get("/api/version").status_code == 200
    finally:
        limit(2048)
    _kill_preview(server)
    r = server.post("/plugin/magnetophoretic/editor/model", json={"path": "lump.stl", "params": {}})
    assert r.status_code == 200, r.text


def _kill_preview(server):
    """End the editor's preview child of this server (it restarts on the next request)."""
    import signal

    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open("/proc/%s/cmdline" % pid, "rb") as f:
                cmd = f.read().split(b"\0")
            with open("/proc/%s/status" % pid) as f:
                ppid = int([line.split()[1] for line in f if line.startswith("PPid:")][0])
        except (OSError, IndexError, ValueError):
            continue
        if ppid == server.proc.pid and b"octoprint_magnetophoretic.jobs.worker" in cmd and b"serve" in cmd:
            os.kill(int(pid), signal.SIGKILL)
            time.sleep(0.3)


def test_the_file_being_printed_is_not_replaced_by_processing(server):
    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    assert server.upload_design(os.path.join(sample, "panel.design.json"), overwrite=True).status_code == 200
    assert server.upload(os.path.join(sample, "panel.gcode"), name="long.gcode").status_code == 201
    server.connect()
    r = server.post("/api/files/local/long.mag.gcode", json={"command": "select", "print": True})
    assert r.status_code == 204
    try:
        server.wait(lambda: server.get("/api/job").json()["state"].startswith("Printing"), 30)
        before = os.path.getmtime(server.uploads("long.mag.gcode"))
        r = server.command("process", path="long.gcode", design="panel")
        assert r.status_code == 409 and "being printed" in r.json()["error"], r.text
        assert os.path.getmtime(server.uploads("long.mag.gcode")) == before
    finally:
        server.post("/api/job", json={"command": "cancel"})
        server.wait(lambda: server.get("/api/job").json()["state"] in ("Operational", "Cancelling"), 60)


def test_a_printer_profile_too_small_for_the_brush_and_fork_is_named(server):
    assert server.get("/api/plugin/magnetophoretic").json()["volume_problem"] is None
    r = server.patch("/api/printerprofiles/_default", json={"profile": {"volume": {"width": 200.0, "depth": 200.0}}})
    assert r.status_code == 200, r.text
    try:
        problem = server.get("/api/plugin/magnetophoretic").json()["volume_problem"]
        assert problem and "X 0..200" in problem and "X222 Y110 (brush.x/y)" in problem, problem
    finally:
        server.patch("/api/printerprofiles/_default", json={"profile": {"volume": {"width": 235.0, "depth": 235.0}}})
    assert server.get("/api/plugin/magnetophoretic").json()["volume_problem"] is None


# -- the second trust pass (#25): files only as uploads, no request thread waits, one ownership rule

def _draw(server, key=None, **data):
    return requests.post(server.url + "/plugin/magnetophoretic/draw", json=data, timeout=120,
                         headers=server.headers(server.api_key if key is None else key))


@pytest.fixture(scope="module")
def printed(server):
    """The sample panel's design and its processed G-code in the server (what /draw draws on)."""
    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    assert server.upload_design(os.path.join(sample, "panel.design.json"), overwrite=True).status_code == 200
    assert server.upload(os.path.join(sample, "panel.gcode"), name="drawn-on.gcode").status_code == 201
    server.wait(lambda: os.path.isfile(server.uploads("drawn-on.mag.gcode")), 120)
    return "drawn-on.mag.gcode"


def test_a_picture_is_never_a_path_from_the_request(server, printed, tmp_path):
    """OctoPrint refuses upload fields a client sends in a form, not in a JSON body: a picture
    named by path there (outside uploads, a FIFO, a missing file) is refused at once, and reads
    nothing; the same field sent in a form is OctoPrint's to refuse."""
    from PIL import Image

    outside = tmp_path / "outside.png"
    Image.new("L", (8, 8), 0).save(outside)
    fifo = tmp_path / "fifo.png"
    os.mkfifo(str(fifo))
    for path in (str(outside), str(fifo), str(tmp_path / "missing.png"), "/etc/passwd"):
        t0 = time.time()
        r = _draw(server, path=printed, preview=True, **{"picture.path": path, "picture.name": "x.png"})
        assert r.status_code == 400 and "file upload" in r.json()["error"], (path, r.text)
        assert time.time() - t0 < 5 and path not in r.text
    r = requests.post(server.url + "/plugin/magnetophoretic/draw", headers=server.headers(),
                      data={"path": printed, "preview": "true", "picture.path": str(outside)}, timeout=60)
    assert r.status_code == 400
    # the engine's slots are free: a test picture draws at once
    assert _draw(server, path=printed, preview=True, test_picture="checkerboard").status_code == 200


def _picture_upload(server, printed, name, data):
    return requests.post(server.url + "/plugin/magnetophoretic/draw", headers=server.headers(), timeout=300,
                         data={"path": printed, "preview": "true"}, files={"picture": (name, data)})


def test_pictures_up_to_the_stated_size_reach_the_plugin(server, printed):
    """The body-size limit covers /draw: a 160 kB and a 19 MB picture are drawn (OctoPrint's own
    limit answered a bare 400 above about 100 kB); a 25 MB one is refused with the README's 20 MB;
    a format outside PNG / JPEG / GIF / BMP / WebP is not parsed, and no message names a path."""
    from PIL import Image

    def png(side):  # noise: PNG cannot compress it, the file is as large as its pixels
        buf = io.BytesIO()
        Image.frombytes("RGB", (side, side), os.urandom(3 * side * side)).save(buf, "PNG")
        return buf.getvalue()

    small = png(230)
    assert 120 << 10 < len(small) < 200 << 10
    r = _picture_upload(server, printed, "small.png", small)
    assert r.status_code == 200, r.text
    big = png(2550)
    assert 18 << 20 < len(big) < 20 << 20
    r = _picture_upload(server, printed, "big.png", big)
    assert r.status_code == 200, r.text
    r = _picture_upload(server, printed, "huge.png", big + b"\0" * (6 << 20))
    assert r.status_code == 413 and "20 MB" in r.json()["error"], r.text
    buf = io.BytesIO()
    Image.new("L", (8, 8), 0).save(buf, "TIFF")
    r = _picture_upload(server, printed, "black.tif", buf.getvalue())
    assert r.status_code == 400 and "not a PNG, JPEG, GIF, BMP or WebP file" in r.json()["error"], r.text
    assert "/tmp" not in r.text and "octoprint-file-upload" not in r.text


def test_bodies_of_the_wrong_json_type_are_refused(server, printed):
    for route in ("/plugin/magnetophoretic/draw", "/plugin/magnetophoretic/editor/model",
                  "/plugin/magnetophoretic/editor/preview", "/plugin/magnetophoretic/editor/generate"):
        for body in ([printed], "x", 5):
            r = requests.post(server.url + route, json=body, headers=server.headers(), timeout=60)
            assert r.status_code == 400 and "JSON object" in r.json()["error"], (route, body, r.text)
    server.connect()  # the printer there: the commands' values are what is refused
    for body in ([1], "x", {"command": "prime", "volume_ul": "lots"}, {"command": "prime", "volume_ul": [5]},
                 {"command": "needle", "down": {"x": 1}}, {"command": "needle", "down": "maybe"},
                 {"command": "injector_mode", "enabled": [True]}, {"command": "process", "path": ["a"]},
                 {"command": "associate", "path": {"a": 1}, "design": "panel"}):
        r = requests.post(server.url + "/api/plugin/magnetophoretic", json=body, headers=server.headers(), timeout=60)
        assert r.status_code == 400, (body, r.status_code, r.text)
    # "false" as text is false (bool("false") would have lowered the needle)
    r = server.command("needle", down="false")
    assert r.status_code == 409 and "already up" in r.json()["error"], r.text
    assert server.get("/api/plugin/magnetophoretic").json()["needle_down"] is False
    r = server.command("validate_settings", settings="all of them")  # the check itself answers: not valid
    assert r.status_code == 200 and r.json()["ok"] is False and "must be an object" in r.json()["errors"][0]


def test_a_design_is_deleted_only_by_its_owner_or_an_admin(server, owned):
    assert server.upload_design(owned, overwrite=True).status_code == 200  # the admin's
    r = server.command("delete_design", key=USER_KEY, design="owned")
    assert r.status_code == 403 and "belongs to another user" in r.json()["error"], r.text
    assert "owned" in [d["id"] for d in server.get("/plugin/magnetophoretic/designs").json()["designs"]]
    assert server.command("delete_design", key=USER_KEY, design="nothing-of-that-name").status_code == 404
    for design in (["owned"], {"a": 1}, None):
        assert server.command("delete_design", design=design).status_code in (400, 404)
    r = server.upload_design(owned, key=USER_KEY)  # the maker's own, now
    assert server.command("delete_design", design="owned").status_code == 200  # the admin may
    assert server.upload_design(owned, key=USER_KEY).status_code == 200
    assert server.command("delete_design", key=USER_KEY, design="owned").status_code == 200  # and the owner


def _burst(url, key, kind, i, files):
    """One request of a burst, in its own process: (status, seconds)."""
    t0 = time.time()
    headers = {"X-Api-Key": key}
    if kind == "gcode":
        r = requests.post(url + "/api/files/local", headers=headers, timeout=600,
                          files={"file": ("burst-%d.gcode" % i, files["gcode"])})
    else:
        r = requests.post(url + "/plugin/magnetophoretic/designs", headers=headers, timeout=600,
                          files=[("file%d" % k, (n, data)) for k, (n, data) in enumerate(files["bundle"].items())],
                          data={"overwrite": "true"})
    return r.status_code, time.time() - t0


def _during(server, kinds, files, key):
    """Run the burst while timing the job API and a pause (409: nothing printing): (codes, slowest)."""
    import concurrent.futures
    import multiprocessing

    slowest = {"job": 0.0, "pause": 0.0}
    with concurrent.futures.ProcessPoolExecutor(max_workers=len(kinds), mp_context=multiprocessing.get_context("fork")) \
            as pool:
        futures = [pool.submit(_burst, server.url, key, kind, i, files) for i, kind in enumerate(kinds)]
        while not all(f.done() for f in futures):
            t0 = time.time()
            assert server.get("/api/job").status_code == 200
            slowest["job"] = max(slowest["job"], time.time() - t0)
            t0 = time.time()
            assert server.post("/api/job", json={"command": "pause", "action": "pause"}).status_code == 409
            slowest["pause"] = max(slowest["pause"], time.time() - t0)
            time.sleep(0.05)
        return [f.result()[0] for f in futures], slowest


def test_no_request_thread_waits_on_heavy_work(server, owned):
    """20 bundle uploads at once, 20 uploads over another user's design, 20 uploads of a design's
    G-code: OctoPrint serves requests from a few threads, and none of them waits for the work (a
    slot is free or the answer comes at once), so the job API and a pause answer in 1 s, or
    about as fast as while OctoPrint takes 20 uploads of G-code of no design (up to 1 s on a busy
    host: it reads every upload in its own loop); the foreign overwrites are refused as soon as
    the record is read, and every G-code file is processed once a slot is free."""
    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    assert server.upload_design(os.path.join(sample, "panel.design.json"), overwrite=True).status_code == 200
    assert server.upload_design(owned, overwrite=True).status_code == 200  # the admin's design
    gcode = open(os.path.join(sample, "panel.gcode"), "rb").read()
    files = {"bundle": _bundle(owned), "gcode": gcode.replace(b";MESH:panel.body.stl", b";MESH:no-design.stl")}
    figures = {}
    codes, figures["gcode of no design"] = _during(server, ["gcode"] * 20, files, server.api_key)
    assert codes == [201] * 20, codes
    codes, figures["bundles"] = _during(server, ["bundle"] * 20, files, server.api_key)
    assert set(codes) <= {200, 429} and 200 in codes, codes
    codes, figures["foreign overwrites"] = _during(server, ["bundle"] * 20, files, USER_KEY)
    assert set(codes) <= {403, 429} and 403 in codes, codes
    files["gcode"] = gcode
    codes, figures["design gcode"] = _during(server, ["gcode"] * 20, files, server.api_key)
    assert codes == [201] * 20, codes
    for i in range(20):
        server.wait(lambda: os.path.isfile(server.uploads("burst-%d.mag.gcode" % i)), 240)
    print("bursts of 20, slowest answers: %s" % json.dumps(figures))
    # a request that waited for the work would take seconds (one panel processes in 2-3 s; 11-22 s
    # were measured before): the bound is 1 s, or OctoPrint's own cost with room for a busy host
    # (while the processing children and the other test worker share the two cores, a job request
    # that waited on nothing took 0.84 s in a fresh CI run, the floor burst's slowest 0.36 s)
    floor = max(figures["gcode of no design"].values())
    for burst, slowest in figures.items():
        for what, seconds in slowest.items():
            assert seconds <= max(1.0, 1.5 * floor + 0.5), (burst, what, seconds, floor)


def test_a_copied_processed_mark_is_not_a_processed_file(server, tmp_path):
    """The mark line of a processed file pasted into another file (a slicer's start G-code): the
    upload is processed as any other, and the file with the pasted line alone is held at its start
    as unprocessed G-code of a design."""
    import re

    sample = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "panel40")
    assert server.upload_design(os.path.join(sample, "panel.design.json"), overwrite=True).status_code == 200
    assert server.upload(os.path.join(sample, "panel.gcode"), name="genuine.gcode").status_code == 201
    server.wait(lambda: os.path.isfile(server.uploads("genuine.mag.gcode")), 120)
    line = re.search(rb"^;MAGNETOPHORETIC PROCESSED [^\n]*\n", open(server.uploads("genuine.mag.gcode"), "rb").read(),
                     re.M).group(0)
    data = open(os.path.join(sample, "panel.gcode"), "rb").read()
    start = data.index(b"\nG28") + 1
    faked = tmp_path / "faked.gcode"
    faked.write_bytes(data[:start] + line + data[start:])
    assert server.upload(str(faked)).status_code == 201
    server.wait(lambda: os.path.isfile(server.uploads("faked.mag.gcode")), 120)
    assert b";MAGNETOPHORETIC INJECT" in open(server.uploads("faked.mag.gcode"), "rb").read()
    # the faked file itself, printed: the plugin does not take it for processed
    server.connect()
    r = server.post("/api/files/local/faked.gcode", json={"command": "select", "print": True})
    assert r.status_code == 204
    try:
        server.wait(lambda: server.get("/api/job").json()["state"].startswith("Paused"), 60)
    finally:
        server.post("/api/job", json={"command": "cancel"})
        server.wait(lambda: server.get("/api/job").json()["state"] in ("Operational",), 60)


def test_paintings_and_outlines_from_a_request_are_checked(server, tmp_path):
    """The editor's painting, regions and own outline are checked as every parameter is: a broken
    code, a painting of another model, regions without a painting and a hostile SVG get their
    reason (400, no server path); a painting as large as the body-size limit allows reaches the
    plugin (not OctoPrint's bare 100 kB refusal); the outline route needs the upload permission."""
    import trimesh

    model = tmp_path / "paintbox.stl"
    trimesh.creation.box([30.0, 30.0, 20.0]).export(str(model))
    server.upload(str(model))
    url = "/plugin/magnetophoretic/editor/preview"
    good = {"faces": 12, "codes": {"0": "4", "1": "4"}}
    r = server.post(url, json={"path": "paintbox.stl", "params": {"paint": good, "model_size": 0}})
    assert r.status_code == 200 and r.json()["figures"]["regions"].keys() == {"0", "1"}, r.text
    for paint, word in (({"faces": 12, "codes": {"0": "4G"}}, "hexadecimal"), ({"faces": 12, "codes": {"0": "3"}},
                        "middle of its tree"), ({"faces": 12, "codes": {"12": "4"}}, "triangle 12"),
                        ({"faces": 99, "codes": {"0": "4"}}, "paint it again"), ("4", "painting must be")):
        r = server.post(url, json={"path": "paintbox.stl", "params": {"paint": paint, "model_size": 0}})
        assert r.status_code == 400 and word in r.json()["error"], (paint, r.text)
        assert server.basedir not in r.text
    r = server.post(url, json={"path": "paintbox.stl", "params": {"regions": [{"region": 1, "size": 3}]}})
    assert r.status_code == 400 and "need a painting" in r.json()["error"], r.text
    # a painting of 1.7 MB (each triangle split in four) is read whole, and refused only for its model
    code = "00003"  # (read from its end: split on 3 sides, then four unpainted children)
    big = {"faces": 200000, "codes": {str(i): code for i in range(120000)}}
    assert len(json.dumps(big)) > 1 << 20
    r = server.post(url, json={"path": "paintbox.stl", "params": {"paint": big, "model_size": 0}})
    assert r.status_code == 400 and "paint it again" in r.json()["error"], r.text[:300]
    # the own outline: read in the preview child, its refusals worded, its permission checked
    outline = "/plugin/magnetophoretic/editor/outline"
    star = open(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "samples", "outlines",
                             "star.svg")).read()
    r = server.post(outline, json={"svg": star})
    assert r.status_code == 200 and len(r.json()["points"]) == 10, r.text
    bomb = ('<?xml version="1.0"?><!DOCTYPE svg [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>'
            '<svg xmlns="http://www.w3.org/2000/svg"><text>&b;</text><rect width="9" height="9"/></svg>')
    for svg, word in ((bomb, "entit"), ("<svg/>", "closed"), ("x" * (1 << 20) + "y", "larger than"), (5, "svg file")):
        r = server.post(outline, json={"svg": svg})
        assert r.status_code == 400 and word in r.json()["error"].lower(), (str(svg)[:40], r.text[:300])
        assert server.basedir not in r.text
    assert server.post(outline, json={"svg": star}, key=None).status_code in (400, 401, 403)  # (CSRF or permission)
