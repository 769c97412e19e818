"""The bistable fork that lowers the needle below the nozzle: the user's G-code snippets move the
head against it; lowering and raising are marked for the plugin (@-commands) and the simulator."""

# Comments never reach a host's send hooks (OctoPrint strips them); these @-commands tell the
# plugin where the needle is. Other hosts and firmware ignore them.
HOST_NEEDLE_DOWN = "@magnetophoretic needle_down"
HOST_NEEDLE_UP = "@magnetophoretic needle_up"
#: Before a print's first block (planning.confirm_first_block): the plugin pauses so the user can watch.
HOST_CONFIRM = "@magnetophoretic confirm_block"


def lift(s):
    """How far the head rises before the fork moves or after a stop: the travel clearance plus
    the needle's drop, mm."""
    return s["injector.travel_clearance"] + s["injector.tip_drop"]


def down(w, s, state=None):
    """Lower the needle with the `injector.fork_down` moves (`state`: the modes they run in)."""
    w.snippet(s["injector.fork_down"], state, "fork down")
    w.needle_down = True
    w.mark("NEEDLE_DOWN")
    w.host(HOST_NEEDLE_DOWN)


def up(w, s, state=None):
    """Raise the needle with the `injector.fork_up` moves."""
    w.snippet(s["injector.fork_up"], state, "fork up")
    w.needle_down = False
    w.mark("NEEDLE_UP")
    w.host(HOST_NEEDLE_UP)
