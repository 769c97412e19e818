"""The editor's state per user, kept on the server so that a page reload (or another browser of the
same user) finds the model, the parameters and the design name where they were. What is stored is
what the user typed; it is checked again when it is read (`EditorApi.editor_session`)."""

import hashlib
import json
import os

from geometry.atomic import write_json

#: The most a user's state may take on disk (a model path, a few parameters and a name).
MAX_BYTES = 16 << 10


class EditorSessions:
    def __init__(self, folder):
        self._folder = os.path.join(folder, "editor_sessions")

    def _path(self, user):
        # the file is named by a digest: a user name never becomes a path
        return os.path.join(self._folder, hashlib.sha256(str(user).encode("utf-8")).hexdigest()[:32] + ".json")

    def read(self, user):
        """The user's stored state (dict), {} when there is none or it cannot be read."""
        try:
            with open(self._path(user), encoding="utf-8") as handle:
                data = json.load(handle)
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def write(self, user, state):
        """Store `state` (a dict already checked by the route) for `user`; ValueError if too large."""
        if len(json.dumps(state)) > MAX_BYTES:
            raise ValueError("the editor's state is larger than %d kB" % (MAX_BYTES >> 10))
        os.makedirs(self._folder, exist_ok=True)
        write_json(self._path(user), state, indent=None)
