"""The editor's state per user, kept on the server so that a page reload (or another browser of the
same user) finds the model, the parameters, the painting and the design name where they were. What
is stored is what the user typed; it is checked again when it is read (`EditorApi.editor_session`).
The painting (per triangle, up to MAX_PAINT_BYTES) is kept in a file of its own beside the rest."""

import hashlib
import json
import os

from geometry.atomic import write_json

#: The most a user's state may take on disk (a model path, the parameters with an own outline's
#: points, and a name), and its painting.
MAX_BYTES = 96 << 10
MAX_PAINT_BYTES = 8 << 20


class EditorSessions:
    def __init__(self, folder):
        self._folder = os.path.join(folder, "editor_sessions")

    def _path(self, user):
        # the file is named by a digest: a user name never becomes a path
        return os.path.join(self._folder, hashlib.sha256(str(user).encode("utf-8")).hexdigest()[:32] + ".json")

    def _paint_path(self, user):
        return self._path(user)[:-len(".json")] + ".paint.json"

    def read(self, user):
        """The user's stored state (dict), {} when there is none or it cannot be read; its
        "paint" when one is kept for its model."""
        data = _load(self._path(user), MAX_BYTES)
        paint = _load(self._paint_path(user), MAX_PAINT_BYTES)
        if paint.get("model") and paint.get("model") == data.get("model") and "paint" in paint:
            data["paint"] = paint["paint"]
        return data

    def write(self, user, state):
        """Store `state` (a dict already checked by the route) for `user`; ValueError if too large.
        A state without "paint" has no painting: one kept before is removed (else a painting the
        user cleared would come back with the next reload)."""
        state = dict(state)
        paint = state.pop("paint", None)
        if len(json.dumps(state)) > MAX_BYTES:
            raise ValueError("the editor's state is larger than %d kB" % (MAX_BYTES >> 10))
        kept = {"model": state.get("model"), "paint": paint}
        if paint is not None and len(json.dumps(kept)) > MAX_PAINT_BYTES:
            raise ValueError("the painting is larger than %d MB" % (MAX_PAINT_BYTES >> 20))
        os.makedirs(self._folder, exist_ok=True)
        write_json(self._path(user), state, indent=None)
        if paint is not None:
            write_json(self._paint_path(user), kept, indent=None)
        elif os.path.exists(self._paint_path(user)):
            os.remove(self._paint_path(user))


def _load(path, limit):
    """The JSON object in `path` ({} when there is none, it is larger than `limit` bytes or broken)."""
    try:
        if os.path.getsize(path) > limit:
            return {}
        with open(path, encoding="utf-8") as handle:
            data = json.load(handle)
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
