"""The design editor's back end in a real `octoprint serve`: previews, generation, bad input, crashes."""

import io
import json
import os
import signal
import time
import zipfile

import numpy as np
import pytest
import trimesh

from octoserver import USER_KEY

EDITOR = "/plugin/magnetophoretic/editor/"


def _upload_mesh(server, mesh, name):
    path = os.path.join(server.basedir, "..", name)
    mesh.export(path)
    r = server.upload(path, name=name)
    assert r.status_code == 201, r.text
    return name


def _upload_bytes(server, data, name):
    path = os.path.join(server.basedir, "..", name)
    with open(path, "wb") as f:
        f.write(data)
    r = server.upload(path, name=name)
    assert r.status_code == 201, r.text
    return name


def _children(pid, word):
    """PIDs of the processes whose parent is `pid` and whose command line holds `word`."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open("/proc/%s/stat" % entry) as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open("/proc/%s/cmdline" % entry, "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and word in cmd:
            found.append(int(entry))
    return found


def _wait_job(server, states=("done", "failed", "cancelled"), timeout=300):
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = server.get(EDITOR + "job").json()["job"]
        if job and job["state"] in states:
            return job
        time.sleep(0.5)
    raise AssertionError("the job did not finish: %s" % job)


def _files(server):
    return sorted(f["path"] for f in server.get("/api/files/local?recursive=true").json()["files"])


@pytest.fixture(scope="module")
def sphere(server):
    return _upload_mesh(server, trimesh.creation.icosphere(subdivisions=4, radius=14.0), "ball.stl")


def test_editor_needs_a_login_and_the_file_permissions(server, sphere):
    for method, path in (("get", "parameters"), ("post", "preview"), ("post", "model"), ("post", "generate"),
                         ("get", "job"), ("post", "cancel"), ("get", "processed"), ("get", "download/ball/body")):
        call = getattr(server, method)
        r = call(EDITOR + path, key=None) if method == "get" else call(EDITOR + path, json={"path": sphere}, key=None)
        # anonymous POSTs meet the CSRF check (400) before the login check
        assert r.status_code in ((401, 403) if method == "get" else (400, 401, 403)), (path, r.status_code)
    # an ordinary user of the "users" group may preview (files download) like an admin
    r = server.post(EDITOR + "preview", json={"path": sphere, "params": {"model_size": 0}}, key=USER_KEY)
    assert r.status_code == 200, r.text


def test_parameters_carry_the_papers_bounds_for_the_needle(server):
    reply = server.get(EDITOR + "parameters").json()
    keys = {p["key"]: p for p in reply["parameters"]}
    assert keys["depth"]["hi"] == 5.0 and keys["screen"]["lo"] == 0.6 and keys["screen"]["hi"] == 1.0
    assert reply["gauge"] == 14 and reply["needle_od"] == pytest.approx(2.108)
    lo, hi = reply["sizes"]["hexagon"]
    # a hexagon's opening is sqrt(3)/2 of its width across corners: 2.5 mm .. 6.5 mm openings
    assert lo * np.sqrt(3) / 2 == pytest.approx(2.5, abs=0.02) and hi * np.sqrt(3) / 2 == pytest.approx(6.5, abs=0.02)
    assert reply["sizes"]["square"] == [pytest.approx(2.5, abs=0.02), pytest.approx(6.5, abs=0.02)]


def test_preview_gives_outlines_statuses_and_figures(server, sphere):
    params = {"model_size": 0, "shape": "square", "cell_size": 4.0, "gap": 1.0, "depth": 3.0}
    model = server.post(EDITOR + "model", json={"path": sphere, "params": params}).json()
    assert model["ok"] and model["faces"] == 5120
    positions = np.frombuffer(__import__("base64").b64decode(model["positions"]), dtype="<f4").reshape(-1, 3)
    assert positions[:, 2].min() == pytest.approx(0.0, abs=1e-4)  # placed on the bed
    start = time.time()
    p = server.post(EDITOR + "preview", json={"path": sphere, "params": params}).json()
    assert time.time() - start < 10
    n = len(p["status"])
    assert n == len(p["counts"]) and all(c == 4 for c in p["counts"]) and n > 60
    f = p["figures"]
    assert f["cells"] == n - f["counts"]["too_close"] and f["cell_ml"] > 0 and f["blocks"] > 5
    grams = f["mixture_g"]
    # 25:35:40:1 by weight
    assert grams["talc"] / grams["mineral_oil"] == pytest.approx(35 / 25, rel=0.02)
    assert grams["iron_powder"] / grams["dye"] == pytest.approx(40, rel=0.1)
    bigger = server.post(EDITOR + "preview", json={"path": sphere, "params": dict(params, cell_size=6.0)}).json()
    assert len(bigger["status"]) < n  # larger cells: fewer of them


@pytest.mark.parametrize("params, words", [
    ({"cell_size": 9.0}, "6.5"), ({"depth": 7}, "depth"), ({"screen": 0.3}, "screen"), ({"shape": "star"}, "shape"),
    ({"gap": 0.1}, "gap"), ({"cell_size": "big"}, "cell_size"), ({"nonsense": 1}, "nonsense"),
])
def test_out_of_bound_parameters_are_refused_with_the_reason(server, sphere, params, words):
    before = _files(server)
    for path in ("preview", "generate"):
        r = server.post(EDITOR + path, json={"path": sphere, "params": dict({"model_size": 0}, **params)})
        assert r.status_code == 400 and words in r.json()["error"], (path, r.text)
    assert _files(server) == before


def test_bad_models_get_a_clear_message_and_nothing_is_written(server):
    junk = _upload_bytes(server, b"this is not a mesh at all\n" * 10, "junk.stl")
    empty = _upload_bytes(server, b"solid nothing\nendsolid nothing\n", "empty.stl")
    torn = _upload_bytes(server, b"o x\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "torn.obj")
    # a "huge" model: the limit is a setting (for small machines); lower it below this one
    r = server.post("/api/settings", json={"plugins": {"magnetophoretic": {"editor": {"max_faces": 2000}}}})
    assert r.status_code == 200
    huge = _upload_mesh(server, trimesh.creation.icosphere(subdivisions=4, radius=10.0), "huge.stl")
    gcode = _upload_bytes(server, b"G28\nG1 X10\n", "plain.gcode")
    before = _files(server)
    designs = server.get("/plugin/magnetophoretic/designs").json()["designs"]
    try:
        for name, words in ((junk, "junk.stl holds no triangles"), (empty, "empty.stl holds no triangles"),
                            (torn, "fewer than 4 usable triangles"),
                            (huge, "5120 triangles, more than the 2000")):
            r = server.post(EDITOR + "preview", json={"path": name, "params": {}})
            assert r.status_code == 400 and words in r.json()["error"], (name, r.text)
            assert server.basedir not in r.json()["error"]  # no disk paths in messages
            r = server.post(EDITOR + "generate", json={"path": name, "params": {}})
            assert r.status_code == 200
            job = _wait_job(server)
            assert job["state"] == "failed" and words in job["error"], (name, job)
        for name, code in ((gcode, 400), ("../config.yaml", 400), ("nope.stl", 404)):
            assert server.post(EDITOR + "preview", json={"path": name, "params": {}}).status_code == code, name
    finally:
        server.post("/api/settings", json={"plugins": {"magnetophoretic": {"editor": {"max_faces": 3000000}}}})
    assert _files(server) == before
    assert server.get("/plugin/magnetophoretic/designs").json()["designs"] == designs


def test_generate_stores_the_design_and_the_body_and_offers_downloads(server, sphere):
    r = server.post(EDITOR + "generate", json={"path": sphere, "name": "ball", "params": {
        "model_size": 0, "shape": "hexagon", "cell_size": 4.0, "gap": 1.0, "depth": 3.0, "access": 8}})
    assert r.status_code == 200 and r.json()["state"] == "running"
    job = _wait_job(server)
    assert job["state"] == "done", job
    result = job["result"]
    s = result["summary"]
    assert s["cells"] == len(result["cells"]) > 40 and s["injectable"] >= 0.95 * s["cells"]
    assert {c["status"] for c in result["cells"]} <= {"ok", "adjusted", "not_injectable"}
    assert len(result["counts"]) == s["cells"]
    # both planning strategies, for the user to choose: fewer or as many stops, each cell over min_fill
    paper, fewest = s["strategies"]["highest"], s["strategies"]["fewest_stops"]
    assert 1 <= fewest["blocks"] <= paper["blocks"] and fewest["added_time_s"] <= paper["added_time_s"]
    assert fewest["fill_min"] >= 0.8 - 1e-3 and paper["fill_mean"] >= fewest["fill_mean"]
    # the figures panel then describes this design (the configured strategy, the paper's by default)
    f = s["figures"]
    assert f["strategy"] == "highest" and f["cells"] == s["cells"] and f["injectable"] == s["injectable"]
    assert f["blocks"] == paper["blocks"] and abs(f["added_time_s"] - paper["added_time_s"]) < 1.0
    assert sum(f["counts"].values()) == s["cells"] and 0 < f["cell_ml"] <= s["liquid_ml"] + 0.01
    assert f["mixture_g"]["iron_powder"] > 0
    assert result["body_path"] == "ball.body.stl" and "ball.body.stl" in _files(server)
    assert "ball" in [d["id"] for d in server.get("/plugin/magnetophoretic/designs").json()["designs"]]
    body = server.get(EDITOR + "download/ball/body")
    assert body.status_code == 200
    mesh = trimesh.load(io.BytesIO(body.content), file_type="stl")
    assert mesh.is_watertight and len(mesh.faces) == s["triangles"]
    bundle = zipfile.ZipFile(io.BytesIO(server.get(EDITOR + "download/ball/bundle").content))
    assert sorted(bundle.namelist()) == ["ball.body.stl", "ball.cells.3mf", "ball.design.json"]
    assert server.get(EDITOR + "download/ball/../../x").status_code == 404
    assert server.get(EDITOR + "download/ball/secret").status_code == 404


def test_a_stored_design_opens_in_the_editor_with_its_model_and_parameters(server, sphere):
    r = server.post(EDITOR + "generate", json={"path": sphere, "name": "reopen", "params": {
        "model_size": 0, "shape": "square", "cell_size": 4.5, "gap": 1.5, "depth": 3.0, "access": 8}})
    assert r.status_code == 200
    assert _wait_job(server)["state"] == "done"
    assert server.session_put({"params": {"cell_size": 3.0}}).status_code == 200
    r = server.post(EDITOR + "open", json={"design": "reopen"})
    assert r.status_code == 200, r.text
    state = r.json()
    assert state["model"] == sphere and state["name"] == "reopen" and state["model_missing"] is None
    assert state["params"]["shape"] == "square" and state["params"]["cell_size"] == 4.5
    assert state["params"]["gap"] == 1.5
    # kept as the user's editor state: a reload of the tab finds it
    again = server.get(EDITOR + "session").json()
    assert again["model"] == sphere and again["params"]["cell_size"] == 4.5
    # a design whose model is not uploaded (made by the CLI elsewhere) opens with its parameters
    # and says which model is missing
    folder = os.path.join(server.basedir, "data", "magnetophoretic", "designs", "reopen")
    json_file = os.path.join(folder, "reopen.design.json")
    record = json.load(open(json_file))
    original = dict(record)
    record["parameters"]["model"] = "/home/someone/gone.stl"
    try:
        with open(json_file, "w") as handle:
            json.dump(record, handle)
        state = server.post(EDITOR + "open", json={"design": "reopen"}).json()
        assert "model" not in state and state["model_missing"] == "gone.stl"
        assert state["params"]["shape"] == "square"
    finally:
        with open(json_file, "w") as handle:
            json.dump(original, handle)
    for bad in ({"design": "../reopen"}, {"design": "nope"}, {"design": 3}, {}):
        assert server.post(EDITOR + "open", json=bad).status_code == 404, bad


def test_cancel_stops_the_worker_and_the_server_survives_worker_crashes(server, sphere):
    params = {"model_size": 0, "cell_size": 3.0, "depth": 3.0, "grid": 0.5}
    assert server.post(EDITOR + "generate", json={"path": sphere, "name": "slow", "params": params}).status_code == 200
    # a second generation while one runs is refused
    assert server.post(EDITOR + "generate", json={"path": sphere, "params": params}).status_code == 409
    time.sleep(1.0)
    assert server.post(EDITOR + "cancel", json={}).status_code == 200
    job = _wait_job(server)
    assert job["state"] == "cancelled"
    assert not _children(server.proc.pid, "worker generate")
    # a generation child that dies (out of memory, a native abort) fails the job, not the server
    assert server.post(EDITOR + "generate", json={"path": sphere, "name": "slow", "params": params}).status_code == 200
    deadline = time.time() + 20
    while not _children(server.proc.pid, "worker generate") and time.time() < deadline:
        time.sleep(0.1)
    for pid in _children(server.proc.pid, "worker generate"):
        os.kill(pid, signal.SIGKILL)
    job = _wait_job(server)
    assert job["state"] == "failed" and "stopped" in job["error"]
    # the preview process likewise: the next request starts a new one
    server.post(EDITOR + "preview", json={"path": sphere, "params": {"model_size": 0}})
    for pid in _children(server.proc.pid, "worker serve"):
        os.kill(pid, signal.SIGKILL)
    r = server.post(EDITOR + "preview", json={"path": sphere, "params": {"model_size": 0}})
    if r.status_code != 200:  # the request that met the dead process says so
        assert "stopped" in r.json()["error"]
        r = server.post(EDITOR + "preview", json={"path": sphere, "params": {"model_size": 0}})
    assert r.status_code == 200 and r.json()["ok"]
    assert server.get("/api/plugin/magnetophoretic").status_code == 200
    assert "slow.body.stl" not in _files(server)
