"""The calibration wizard's routes: its state, and one POST per action (`calibration.Calibration`).
Moving the head or the syringe needs the injector permission, printing a target also the print
permission, saving a value the hardware settings permission.
"""

import flask
import octoprint.plugin
from octoprint.access.permissions import Permissions

from .api import PERM_HARDWARE, PERM_INJECTOR, json_object, replies, require, user_name

#: Actions that only compute (a proposal from what the user entered): the injector permission.
#: Printing: also the print permission. Saving: the hardware settings permission.
PRINTS = {"print_target", "print_wells"}
SAVING = {"save"}


class CalibrationApi(octoprint.plugin.BlueprintPlugin):
    """Routes of the calibration wizard; it reaches the service as `self._calibration`."""

    @octoprint.plugin.BlueprintPlugin.route("/calibration", methods=["GET"])
    @Permissions.STATUS.require(403)
    def calibration_state(self):
        return flask.jsonify(_with_permissions(self._calibration.state()))

    @octoprint.plugin.BlueprintPlugin.route("/calibration", methods=["POST"])
    @replies
    def calibration_action(self):
        body = json_object()
        action = body.get("action")
        require(PERM_HARDWARE if action in SAVING else PERM_INJECTOR)
        if action in PRINTS:
            require(Permissions.PRINT)
        if action == "first_print":
            require(Permissions.PRINT)
            require(Permissions.FILES_UPLOAD)  # it stores a design and a G-code file
        body["_user"] = user_name()  # who stores the test panel's design: never what the body says
        return flask.jsonify(_with_permissions(self._calibration.run(action, body)))


def _with_permissions(state):
    """The wizard's state and what this user may do in it (its buttons say why they are off)."""
    state["permissions"] = {"injector": PERM_INJECTOR.can(), "hardware": PERM_HARDWARE.can(),
                            "print": Permissions.PRINT.can()}
    return state
