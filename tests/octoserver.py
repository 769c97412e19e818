"""A real `octoprint serve` on 127.0.0.1 with a temporary basedir, the plugin and the bundled
Virtual Printer, for the plugin's tests."""

import os
import shutil
import socket
import subprocess
import sys
import time

import requests
import yaml

API_KEY = "magnetophoretic_test_key_0123456789"
USER_KEY = "magnetophoretic_user_key_0123456789"
#: The Virtual Printer's room temperature, degC: a little below the slices' 215 degC nozzle (and
#: above their 60 degC bed, which M190 S then need not wait for).
WARM = 205.0
ADMIN = object()  # the admin's key, whatever it is (None: no key)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`password` and `api_key` are the admin's (the tests' fixed ones by default); a second
    user, "maker" (group users), is made for the tests' permission checks unless `maker` is False;
    the calibration wizard counts as seen unless `calibration_seen` is False (a first run)."""

    def __init__(self, basedir, extruders=2, port=None, password="test", api_key=API_KEY, maker=True,
                 calibration_seen=True, plugins=None, plugin_settings=None):
        self.basedir = str(basedir)
        self.port = port or free_port()
        self.url = "http://127.0.0.1:%d" % self.port
        self.proc = None
        self.extruders = extruders
        self.password = password
        self.api_key = api_key
        self.maker = maker
        self.calibration_seen = calibration_seen
        self.plugins = plugins or {}                   # {module name: source} put in basedir/plugins
        self.plugin_settings = plugin_settings or {}   # {plugin: settings} merged into config.yaml

    # -- lifecycle
    def write_config(self):
        os.makedirs(self.basedir, exist_ok=True)
        config = {
            "server": {"firstRun": False, "onlineCheck": {"enabled": False}, "pluginBlacklist": {"enabled": False},
                       "seenWizards": {"corewizard": 4, "backup": None, "tracking": None, "file_check": 1,
                                       # the calibration wizard opens from the settings tab in
                                       # the tests; a first-run dialog would cover every page
                                       "magnetophoretic": 1}},
            "devel": {"enableRateLimiter": False},
            "plugins": {
                "_disabled": ["discovery", "announcements", "softwareupdate", "tracking", "pluginmanager",
                              "achievements", "firmware_check", "health_check"],
                "tracking": {"enabled": False},
                # processed prints in the tests run through (one test turns the pause on)
                "magnetophoretic": {"planning": {"confirm_first_block": False}},
                # its heaters start warm: it heats at 10 degC/s, so from 21 degC every print began
                # with 25 s of waiting for M190/M109 (what a test looks at starts after them)
                "virtual_printer": {"enabled": True, "numExtruders": self.extruders, "sharedNozzle": True,
                                    "okAfterResend": False, "simulateReset": False,
                                    "ambientTemperature": WARM},
            },
            "serial": {"log": True, "logPositionOnCancel": False},
            # an Ender 3 Pro's reach (the injector's fork and the brush sit at X 228-230), one
            # extruder as OctoPrint's default profile has: the plugin offers the fix
            "printerProfiles": {"default": "_default",
                                "defaultProfile": {"volume": {"width": 235.0, "depth": 235.0, "height": 250.0}}},
            "api": {"allowCrossOrigin": False},
        }
        for name, values in self.plugin_settings.items():
            config["plugins"].setdefault(name, {}).update(values)
        if self.plugins:
            os.makedirs(os.path.join(self.basedir, "plugins"), exist_ok=True)
            for name, source in self.plugins.items():
                with open(os.path.join(self.basedir, "plugins", name + ".py"), "w") as f:
                    f.write(source)
        if not self.calibration_seen:  # the first run of the plugin: its calibration wizard shows
            del config["server"]["seenWizards"]["magnetophoretic"]
        with open(os.path.join(self.basedir, "config.yaml"), "w") as f:
            yaml.safe_dump(config, f)
        users = {
            "admin": {"password": None, "active": True, "apikey": self.api_key, "groups": ["admins", "users"],
                      "permissions": [], "settings": {}, "roles": ["user", "admin"]},
            "maker": {"password": None, "active": True, "apikey": USER_KEY, "groups": ["users"], "permissions": [],
                      "settings": {}, "roles": ["user"]},
        }
        subprocess.run([sys.executable, "-m", "octoprint", "--basedir", self.basedir, "user", "add", "admin",
                        "--password", self.password, "--admin"], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        if self.maker:
            subprocess.run([sys.executable, "-m", "octoprint", "--basedir", self.basedir, "user", "add", "maker",
                            "--password", "test"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        else:
            del users["maker"]
        path = os.path.join(self.basedir, "users.yaml")
        with open(path) as f:
            data = yaml.safe_load(f)
        for name, extra in users.items():
            data[name]["apikey"] = extra["apikey"]
            data[name]["groups"] = extra["groups"]
        with open(path, "w") as f:
            yaml.safe_dump(data, f)
        # printer profile: two extruders (the injector is T1), as the plugin asks for
        profiles = os.path.join(self.basedir, "printerProfiles")
        os.makedirs(profiles, exist_ok=True)

    def start(self, timeout=90):
        self.write_config()
        self.launch()
        return self.wait_ready(timeout)

    def restart(self, timeout=90):
        """Stop OctoPrint (as a crash or a reboot would, mid-print) and start it again."""
        self.stop()
        self.launch()
        return self.wait_ready(timeout)

    def wait_ready(self, timeout=90):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError("octoprint exited: " + self.log_tail())
            try:
                if requests.get(self.url + "/online.txt", timeout=2).status_code == 200:
                    break
            except requests.RequestException:
                pass
            time.sleep(0.5)
        else:
            raise RuntimeError("octoprint did not come up: " + self.log_tail())
        # the REST API is usable once the plugin answers
        while time.time() < deadline:
            r = self.get("/api/plugin/magnetophoretic")
            if r.status_code == 200:
                return self
            time.sleep(0.5)
        raise RuntimeError("the plugin did not load: %s" % self.log_tail())

    def launch(self):
        """Start `octoprint serve` on the written basedir without waiting for it."""
        log = open(os.path.join(self.basedir, "serve.log"), "ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "octoprint", "serve", "--host", "127.0.0.1", "--port",
                                      str(self.port), "--basedir", self.basedir, "--iknowwhatimdoing"],
                                     stdout=log, stderr=subprocess.STDOUT)

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def log_tail(self, n=4000):
        parts = []
        for name in ("serve.log", "logs/octoprint.log"):
            path = os.path.join(self.basedir, name)
            if os.path.isfile(path):
                with open(path, "rb") as f:
                    parts.append(f.read()[-n:].decode("utf-8", "replace"))
        return "\n".join(parts)

    # -- REST
    def headers(self, key=ADMIN):
        key = self.api_key if key is ADMIN else key
        return {"X-Api-Key": key} if key else {}

    def get(self, path, key=ADMIN, **kw):
        return requests.get(self.url + path, headers=self.headers(key), timeout=60, **kw)

    def post(self, path, json=None, key=ADMIN, **kw):
        return requests.post(self.url + path, json=json, headers=self.headers(key), timeout=300, **kw)

    def patch(self, path, json=None, key=ADMIN, **kw):
        return requests.patch(self.url + path, json=json, headers=self.headers(key), timeout=60, **kw)

    def session_put(self, body, key=ADMIN):
        """PUT the editor's state (a raw JSON body: NaN as JSON's NaN)."""
        import json as _json

        return requests.put(self.url + "/plugin/magnetophoretic/editor/session", data=_json.dumps(body),
                            headers=dict(self.headers(key), **{"Content-Type": "application/json"}), timeout=60)

    def command(self, command, key=ADMIN, **data):
        return self.post("/api/plugin/magnetophoretic", json=dict(data, command=command), key=key)

    def connect(self):
        r = self.post("/api/connection", json={"command": "connect", "port": "VIRTUAL", "baudrate": 115200,
                                                "printerProfile": "_default", "autoconnect": False})
        assert r.status_code == 204, r.text
        self.wait(lambda: self.get("/api/connection").json()["current"]["state"] == "Operational", 30)
        # a real Marlin starts in absolute positioning, and slicers' start G-code counts on it; the
        # Virtual Printer starts relative, which times every absolute coordinate as a move of that
        # length (a 14 mm panel's skirt took 40 s a loop instead of 0.5 s)
        # its moves 10 times faster (its feedrate and flow factors): it sleeps a tenth of each
        # move's time, so the plastic below a panel's first block took 40 s; the injection's
        # dwells (G4) keep their time, and with them the moments a test looks at
        r = self.post("/api/printer/command", json={"commands": ["G90", "M220 S1000", "M221 S1000"]})
        assert r.status_code == 204, r.text

    def wait(self, predicate, timeout=30, step=0.25):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if predicate():
                return True
            time.sleep(step)
        raise AssertionError("timed out waiting for the server")

    def upload(self, path, name=None, select=False, print_=False, key=ADMIN):
        with open(path, "rb") as f:
            files = {"file": (name or os.path.basename(path), f, "application/octet-stream")}
            data = {"select": "true" if select else "false", "print": "true" if print_ else "false"}
            return requests.post(self.url + "/api/files/local", files=files, data=data, headers=self.headers(key),
                                 timeout=600)

    def upload_design(self, design_json, key=ADMIN, overwrite=False, timeout=120):
        """POST the bundle beside `design_json` (or, given a {name: bytes} dict, those files)."""
        if isinstance(design_json, dict):
            files = [("file%d" % i, (n, data)) for i, (n, data) in enumerate(design_json.items())]
        else:
            folder = os.path.dirname(design_json)
            names = [f for f in os.listdir(folder) if f.endswith((".design.json", ".body.stl", ".cells.3mf"))]
            files = [("file%d" % i, (n, open(os.path.join(folder, n), "rb").read())) for i, n in enumerate(names)]
        return requests.post(self.url + "/plugin/magnetophoretic/designs", files=files,
                             data={"overwrite": "true"} if overwrite else {}, headers=self.headers(key),
                             timeout=timeout)

    def uploads(self, *parts):
        return os.path.join(self.basedir, "uploads", *parts)

    def serial_log(self):
        path = os.path.join(self.basedir, "logs", "plugin_virtual_printer_serial.log")
        if not os.path.isfile(path):
            path = os.path.join(self.basedir, "logs", "serial.log")
        with open(path, "rb") as f:
            return f.read().decode("utf-8", "replace")


def copy_tree(src, dst):
    shutil.copytree(src, dst, dirs_exist_ok=True)
