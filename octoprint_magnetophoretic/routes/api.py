"""The plugin's HTTP layer: the SimpleApi commands, the design store's routes and the one table
(`STATUS`) that turns a refusal into an HTTP answer. Every route checks an OctoPrint permission
first; nothing a request names is used before `Processor.storage_path` or the store checked it.

`Api` is a mixin of the plugin class (OctoPrint finds routes on the plugin object); it reaches
the plugin's parts as `self._config`, `_store`, `_processor`, `_drawing` and `_control`.
"""

import functools
import os
import re
import stat
import tempfile

import flask
import octoprint.plugin
from flask_babel import gettext
from octoprint.access.permissions import Permissions

from geometry.bundle import DesignError
from geometry.cells import CellBoundsError
from geometry.picture import MAX_BYTES as MAX_PICTURE
from geometry.picture import TEST_PICTURES, PictureError, check_text
from geometry.schema import Field, coerce_rows

from .. import __version__
from ..config import worded
from ..designs import DesignExists, NotOwner
from ..editor import EditorBusy, EditorError
from ..errors import BadRequest, Busy, Conflict, Forbidden, NotFound, Printing, Refused, TimedOut, TooLarge, Unavailable

IDENTIFIER = "magnetophoretic"
MAX_UPLOAD = 200 << 20
#: The /draw request's switches beside engine.draw.FIT's fit (rows: "true", "1", "on" … accepted,
#: anything else refused with its name).
DRAW_SWITCHES = (
    Field("append", False, "bool", help="store the print followed by the drawing"),
    Field("preview", False, "bool", help="only plan: which cells turn dark, nothing stored"),
    Field("cells", False, "bool", help="with preview: the cells' triangles for the 3D view"),
)


#: (error class, HTTP status, kind in the answer); the first class that matches decides.
STATUS = (
    (Forbidden, 403, "forbidden"), (NotOwner, 403, "forbidden"),
    (NotFound, 404, "missing"),
    (Printing, 409, "printing"), (DesignExists, 409, "exists"), (Conflict, 409, "conflict"),
    (EditorBusy, 429, "busy"), (Busy, 429, "busy"), (EditorError, 409, "conflict"),
    (TooLarge, 413, "too_large"), (TimedOut, 504, "timeout"), (Unavailable, 503, "unavailable"),
    (CellBoundsError, 400, "bounds"), (BadRequest, 400, "bad"), (DesignError, 400, "bad"),
)


class LazyPermission:
    """A permission of this plugin: it exists once OctoPrint ran the permissions hook."""

    def __init__(self, key):
        self.key = key

    def can(self):
        perm = getattr(Permissions, "PLUGIN_%s_%s" % (IDENTIFIER.upper(), self.key), None)
        try:
            return bool(perm and perm.can())
        except Exception:
            return False


PERM_INJECTOR = LazyPermission("INJECTOR")
PERM_HARDWARE = LazyPermission("HARDWARE")


def refusal(exc):
    """The JSON answer for a refusal (an error of a class in `STATUS`)."""
    for cls, status, kind in STATUS:
        if isinstance(exc, cls):
            body = {"ok": False, "kind": kind, "error": str(exc)}
            body.update(getattr(exc, "extra", None) or {})
            return flask.make_response(flask.jsonify(body), status)
    raise exc


def replies(handler):
    """Decorate a request handler: refusals it raises become their answers."""

    @functools.wraps(handler)
    def answer(*args, **kwargs):
        try:
            return handler(*args, **kwargs)
        except (Refused, DesignError, EditorError, CellBoundsError) as exc:
            return refusal(exc)

    return answer


def require(permission):
    """Raise Forbidden unless the current user has `permission`."""
    if not permission.can():
        raise Forbidden("you do not have the permission for this")


def user_name():
    """The name of the user behind the current request (session or API key), or None."""
    try:
        from flask_login import current_user

        return current_user.get_name() if current_user and not current_user.is_anonymous else None
    except Exception:
        return None


#: The temporary files OctoPrint's upload handler (tornado's UploadStorageFallbackHandler) writes.
_STREAMED = re.compile(r"^octoprint-file-upload-.*\.tmp$")


def json_object():
    """The request's JSON body as a dict ({} for none), or BadRequest for a body that is JSON but
    not an object (a list, a string, a number)."""
    if not flask.request.get_data(cache=True):
        return {}
    body = flask.request.get_json(silent=True)
    if not isinstance(body, dict):
        raise BadRequest("the request body must be a JSON object")
    return body


def streamed_files(suffixes):
    """{field: (file name the client gave, temporary path)} of the files OctoPrint's upload handler
    streamed to disk for this request. Only a multipart request's form fields count (OctoPrint
    refuses clients that send those fields themselves there, not in a JSON body or a query), and
    each path must be a regular file OctoPrint's handler wrote in the temporary folder."""
    if flask.request.mimetype != "multipart/form-data":
        return {}
    name_suffix, path_suffix = suffixes
    form = flask.request.form
    found = {}
    tmp = os.path.realpath(tempfile.gettempdir())
    for key in list(form.keys()):
        if not key.endswith(path_suffix):
            continue
        field, path = key[: -len(path_suffix)], form[key]
        real = os.path.realpath(path)
        try:
            regular = stat.S_ISREG(os.lstat(path).st_mode)
        except OSError:
            regular = False
        if os.path.dirname(real) != tmp or not _STREAMED.match(os.path.basename(real)) or not regular:
            raise BadRequest("the upload %s did not arrive as a file" % field)
        found[field] = (form.get(field + name_suffix) or field, path)
    return found


def upload_asked(flag):
    """Whether the upload being handled asked to "select" or "print" its file (and may)."""
    try:
        if not flask.has_request_context():
            return False
        value = flask.request.values.get(flag, "")
        allowed = Permissions.PRINT.can() if flag == "print" else Permissions.FILES_SELECT.can()
        return value in ("true", "True", "yes", "1", "on") and allowed
    except Exception:
        return False


class Api(octoprint.plugin.SimpleApiPlugin, octoprint.plugin.BlueprintPlugin):
    """SimpleApi commands and the design store's routes."""

    COMMANDS = {
        # command: (permission, required fields)
        "injector_mode": (PERM_INJECTOR, ["enabled"]),
        "prime": (PERM_INJECTOR, ["volume_ul"]),
        "retract": (PERM_INJECTOR, ["volume_ul"]),
        "needle": (PERM_INJECTOR, ["down"]),
        "test_inject": (PERM_INJECTOR, ["volume_ul"]),
        "fix_profile": (Permissions.SETTINGS, []),
        "validate_settings": (Permissions.SETTINGS, ["settings"]),
        "associate": (Permissions.FILES_UPLOAD, ["path"]),
        "delete_design": (Permissions.FILES_DELETE, ["design"]),
        "process": (Permissions.FILES_UPLOAD, ["path"]),
    }

    def is_api_protected(self):
        return True

    def is_blueprint_protected(self):
        return True

    def is_blueprint_csrf_protected(self):
        return True

    def get_api_commands(self):
        return {command: fields for command, (_, fields) in self.COMMANDS.items()}

    @replies
    def on_api_get(self, request):
        require(Permissions.STATUS)
        return flask.jsonify(self.status())

    @replies
    def on_api_command(self, command, data):
        require(self.COMMANDS[command][0])
        if command in ("injector_mode", "prime", "retract", "needle", "test_inject"):
            self._control.command(command, data)
            return flask.jsonify(self.status())
        if command == "fix_profile":
            return flask.jsonify(self._control.fix_profile(self._printer_profile_manager))
        if command == "validate_settings":
            errors = self._config.validate(data.get("settings"))
            # errors: as the engine says them (keys, for scripts); problems: in the page's words
            return flask.jsonify({"ok": not errors, "errors": errors, "problems": [worded(e) for e in errors]})
        if command == "associate":
            self._store.associate(self._processor.storage_path(data.get("path")), data.get("design"))
            return flask.jsonify({"ok": True})
        if command == "delete_design":
            design_id = data.get("design")
            if not isinstance(design_id, str) or design_id not in self._store.ids():
                raise NotFound("there is no design %s" % (design_id if isinstance(design_id, str) else "of that id"))
            self._store.delete(design_id, user=user_name(), admin=Permissions.ADMIN.can())
            return flask.jsonify({"ok": True})
        # process: a stored file with its design
        return flask.jsonify(self._processor.process_stored(self._processor.storage_path(data.get("path")),
                                                            data.get("design")))

    def status(self):
        """The injector's state and what the panels show beside it."""
        state = self._control.state()
        state.update({"profile_problem": self._control.profile_problem(),
                      "volume_problem": self._control.volume_problem(),
                      "firmware_problem": self._control.firmware_problem(),
                      "designs": self._store.summary() if self._store else [],
                      "printing": self._printer.is_printing() or self._printer.is_paused(),
                      "operational": self._printer.is_operational(), "version": __version__,
                      "permissions": {"injector": PERM_INJECTOR.can(), "hardware": PERM_HARDWARE.can()}})
        return state

    # -- the design store
    @octoprint.plugin.BlueprintPlugin.route("/designs", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)
    @replies
    def upload_design(self):
        files = {}
        total = 0
        # OctoPrint's upload handler has streamed each part to a temporary file (streamed_files)
        for field, (name, tmp) in streamed_files(self._config.upload_suffixes()).items():
            total += os.path.getsize(tmp)
            if total > MAX_UPLOAD:
                raise TooLarge("the design bundle is larger than %d MB" % (MAX_UPLOAD >> 20))
            files[os.path.basename(name)] = tmp  # a path: the store copies it, nothing is read into memory
        if not files:
            raise BadRequest("no file in the upload")
        overwrite = str(flask.request.values.get("overwrite", "")).lower() in ("1", "true", "yes")
        design_id = self._store.add_bundle(files, owner=user_name(), overwrite=overwrite,
                                           admin=Permissions.ADMIN.can())
        self._notify("designs", gettext("Design %(name)s stored", name=design_id))
        return flask.jsonify({"ok": True, "design": design_id, "designs": self._store.summary()})

    # -- drawing with the magnet
    @octoprint.plugin.BlueprintPlugin.route("/draw", methods=["POST"])
    @Permissions.FILES_UPLOAD.require(403)  # it runs native code on the server and stores a file
    @replies
    def draw(self):
        """A drawing of a picture onto a printed design: multipart with an optional `picture` file,
        or JSON; fields `path` (the print's G-code), `design`, `test_picture` or `text`, the fit (`threshold`,
        `dither`, `scale`, `rotate`, `shift_u`, `shift_v`) and DRAW_SWITCHES (`append`, `preview`,
        `cells`)."""
        suffixes = self._config.upload_suffixes()
        if flask.request.mimetype == "multipart/form-data":
            values = flask.request.form
            streamed = streamed_files(suffixes)
        else:
            values, streamed = json_object(), {}
            if any(str(key) == "picture" or str(key).endswith(suffixes) for key in values):
                raise BadRequest("a picture comes as a file upload (multipart/form-data), never as a path")
        unknown = sorted(set(streamed) - {"picture"})
        if unknown:
            raise BadRequest("the only file a drawing takes is its picture (not %s)" % ", ".join(unknown))
        picture = streamed["picture"][1] if "picture" in streamed else None
        if picture is not None and os.path.getsize(picture) > MAX_PICTURE:
            raise TooLarge("the picture is larger than %d MB" % (MAX_PICTURE >> 20))
        test, text = values.get("test_picture"), values.get("text")
        if text is not None and picture is None:
            try:
                check_text(text)  # before a worker starts
            except PictureError as exc:
                raise BadRequest(str(exc)) from None
            test = None
        elif picture is None and test not in TEST_PICTURES:
            raise BadRequest("send a picture, a text, or test_picture one of %s" % ", ".join(TEST_PICTURES))
        from ..engine.draw import check_fit

        fit = check_fit({k: values.get(k) for k in ("threshold", "dither", "scale", "rotate", "shift_u", "shift_v")},
                        BadRequest)
        design = values.get("design")
        if design is not None and (not isinstance(design, str) or design not in self._store.ids()):
            raise NotFound("no such design")
        switches = coerce_rows(DRAW_SWITCHES, values, BadRequest)
        path = self._processor.storage_path(values.get("path"))
        return flask.jsonify(self._drawing.draw(path, design, picture=picture, test_picture=None if picture else test,
                                                  text=None if picture else text, fit=fit, **switches))

    @octoprint.plugin.BlueprintPlugin.route("/designs", methods=["GET"])
    @Permissions.FILES_LIST.require(403)
    def list_designs(self):
        return flask.jsonify({"designs": self._store.summary()})
