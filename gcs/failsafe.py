"""PX4's failsafes named: what the vehicle says and does, turned into one cause, its reaction and
the remedy (issue 25).

:class:`Diagnoser` (pure apart from the clock it is handed) takes the vehicle's status texts and
events ("Failsafe activated: … No valid global position estimate", "Critical battery level", …),
facts the GCS observes itself (a GPS report without a fix), and the flight modes it switches to,
and turns them into one :class:`Failsafe` — the cause in PX4's own words, its reaction (the
mode), the remedy — announced in one line at most :data:`REACTION_WAIT_S` after PX4 reported it.
A mode change away from MISSION that the GCS did not command (:func:`commanded`) and that no
failsafe explains is someone else's (RC, another GCS): ``mode_taken``. Several causes in one
sortie: the one ranked first in :data:`CAUSES` names it (a GPS loss also makes PX4 report its
geofence, which the GCS used to blame). :mod:`gcs.monitor` feeds it from the telemetry streams.
"""

from __future__ import annotations

from dataclasses import dataclass

# PX4 reports a failsafe and switches the mode within a few hundred ms of each other, in either
# order: a report waits this long for the other half before it is announced (the issue asks
# for the announcement within 2 s of PX4's report).
REACTION_WAIT_S = 1.0
# A mode change right after the link came back is PX4's data-link failsafe (its text was sent
# while nobody heard it).
LINK_BACK_WINDOW_S = 3.0
# A mode the GCS itself asked for (gcs.session.vehicle_action) is expected for this long.
COMMANDED_WINDOW_S = 5.0
# Flight modes in which the vehicle comes down by itself; in any other mode after a failsafe the
# vehicle is in someone's hands and the GCS stops following it after ``stop_wait_s``.
DESCENDING_MODES = ("LAND", "RETURN_TO_LAUNCH")


@dataclass(frozen=True)
class Cause:
    """One reason PX4 leaves a mission: its words (lower case, as they appear in its status
    texts and events), the cause and the remedy in the operator's words."""

    name: str
    words: tuple[str, ...]
    what: str
    remedy: str


# Ranked: when several are heard in one sortie, the first names it. The words are PX4 1.16's
# as PX4 SITL sent them (its failsafe events, e.g. "Failsafe activated: Autopilot disengaged,
# switching to Descend / - Navigation error: No valid global position estimate" on GPS loss,
# "Critical battery level: switching to RTL in 5 seconds"; its status texts "Low battery",
# "Preflight: GPS fix too low", "Geofence: approaching or outside geofence"; "Failsafe: blind
# land" is its console's) and our simulator's, which says the same.
CAUSES = (
    Cause("gps_lost", ("no valid global position", "no valid position estimate", "blind land",
                       "blind descent", "gps fix too low", "gps lost"),
          "GPS lost", "restore the GPS fix (receiver, antenna, open sky; PX4 SITL: param "
          "SIM_GPS_USED 10) and put the vehicle back on the take-off spot"),
    Cause("battery_emergency", ("emergency battery", "dangerously low battery"),
          "battery at its emergency level", "swap the battery"),
    Cause("battery_critical", ("critical battery", "battery critical"),
          "battery at its critical level", "swap the battery"),
    Cause("flight_time_low", ("remaining flight time low",),
          "flight time left just enough to return", "swap the battery"),
    Cause("battery_low", ("low battery", "battery low"), "battery low", "swap the battery"),
    Cause("datalink_lost", ("connection to ground station lost", "no connection to the ground "
                            "control station", "data link lost"),
          "data link to the GCS lost for longer than PX4's COM_DL_LOSS_T",
          "fix the radio link (range, antenna, interference) and swap the battery if it is low"),
    Cause("geofence", ("geofence violation:", "geofence: approaching", "geofence: exceeding",
                       "geofence breach"),
          "geofence breached", "compare the flown track with the plan's fence (`gcs preview "
          "DIR`) and check the vehicle's position estimate"),
    Cause("mode_taken", (), "flight mode changed by someone else (RC or another GCS)",
          "agree who flies the vehicle and land it"),
)
CAUSE = {c.name: c for c in CAUSES}
_RANK = {c.name: i for i, c in enumerate(CAUSES)}

_REACTIONS = {"LAND": "landing where it is", "RETURN_TO_LAUNCH": "returning to launch",
              "HOLD": "holding its position", "MISSION": "flying on with the mission",
              "POSCTL": "in position control (a pilot flies it)",
              "ALTCTL": "in altitude control (a pilot flies it)",
              "MANUAL": "in manual (a pilot flies it)", "READY": "landed"}


def classify(text: str) -> Cause | None:
    """The cause a vehicle message names (PX4's words), or None. Pure."""
    low = text.lower()
    for c in CAUSES:
        if any(w in low for w in c.words):
            return c
    return None


def one_line(text: str) -> str:
    """A vehicle message on one line: PX4's failsafe events list their reasons on lines of
    their own ("- Navigation error: …"), joined here with "; "."""
    parts = [p.strip().lstrip("-").strip() for p in text.splitlines()]
    return "; ".join(p for p in parts if p)


def reaction(mode: str) -> str:
    """What the vehicle does in flight mode ``mode``, in words."""
    return _REACTIONS.get(mode, f"in {mode}")


@dataclass(frozen=True)
class Failsafe:
    """PX4 left the mission (or warned): the cause, PX4's own words, its reaction (the flight
    mode it switched to) and when PX4's report arrived (UNIX s)."""

    cause: Cause
    said: str
    mode: str
    heard_t: float

    @property
    def leaves_mission(self) -> bool:
        return self.mode != "MISSION"

    def line(self) -> str:
        """One line for the operator: cause, PX4's words, its reaction."""
        return (f"PX4 failsafe: {self.cause.what} (PX4: \"{self.said}\"); the vehicle is "
                f"{reaction(self.mode)} ({self.mode})")

    def record(self) -> dict:
        return {"cause": self.cause.name, "what": self.cause.what, "said": self.said,
                "mode": self.mode, "reaction": reaction(self.mode),
                "heard_t": round(self.heard_t, 3)}


class Diagnoser:
    """What the vehicle says and does in one sortie → :class:`Failsafe` announcements.

    Feed it ``on_text`` (status texts, events), ``on_mode`` (flight modes, with whether the GCS
    expects the mode and whether the link just came back) and ``tick`` (~10 Hz); it calls
    ``say(failsafe)`` when a cause is known together with PX4's reaction, when a better-ranked
    cause is heard, and when the reaction changes (a low-battery warning that becomes a
    return). ``now`` is passed in, so it is tested without a clock."""

    def __init__(self, say):
        self.say = say
        self.current: Failsafe | None = None
        self.history: list[Failsafe] = []
        self.mode = "?"
        self._mission_seen = False
        self._text: tuple[Cause, str, float] | None = None
        self._fact = False              # _text is from telemetry, not the vehicle's words
        self._mode_change: tuple[str, float, bool] | None = None

    def _better(self, c: Cause) -> bool:
        best = self.current.cause if self.current is not None else None
        if self._text is not None and (best is None or _RANK[self._text[0].name] < _RANK[best.name]):
            best = self._text[0]
        return best is None or _RANK[c.name] < _RANK[best.name]

    def on_text(self, text: str, now: float) -> None:
        c = classify(text)
        if c is None:
            return
        if self._better(c) or (self._fact and self._text is not None
                               and self._text[0] is c):
            self._text = (c, one_line(text), now)     # PX4's words over the GCS's own
            self._fact = False
            self._mode_change = None

    def on_fact(self, cause: str, said: str, now: float) -> None:
        """What the vehicle's telemetry shows (e.g. GPS_RAW_INT with no fix) where its words
        may not come: PX4 says its GPS failsafe only in an event, and events can be lost
        (MAVSDK: "Events got lost"). PX4's own words, if they come within the wait, win."""
        c = CAUSE[cause]
        if self._better(c):
            self._text = (c, said, now)
            self._fact = True
            self._mode_change = None

    def on_mode(self, mode: str, now: float, *, expected: bool = False,
                link_back: bool = False, flying: bool = True) -> None:
        """``expected``: the GCS commanded this mode, or the mission's own end (its RTL item)
        or the vehicle is on the ground; ``link_back``: the link was down or just came back;
        ``flying``: armed and in the air."""
        if mode == self.mode:
            return
        self.mode = mode
        if mode == "MISSION":
            self._mission_seen = True
            self._mode_change = None
            return
        if not self._mission_seen or expected or self._text is not None:
            return              # a text waiting for its reaction takes this mode with it
        if self.current is not None:
            if self.current.mode != mode and flying:    # the same cause, a new reaction
                self._announce(Failsafe(self.current.cause, self.current.said, mode, now))
            return
        self._mode_change = (mode, now, link_back)

    def tick(self, now: float, *, flying: bool = True) -> None:
        """Announce what has waited long enough. ``flying``: armed and in the air (a mode
        change of a vehicle that has landed meanwhile is its landing, nobody's takeover)."""
        if self._text is not None:
            c, text, t = self._text
            if self.mode != "MISSION" or now - t >= REACTION_WAIT_S:
                self._text = None
                self._mode_change = None
                self._announce(Failsafe(c, text, self.mode, t))
        elif self._mode_change is not None and now - self._mode_change[1] >= REACTION_WAIT_S:
            mode, t, link_back = self._mode_change
            self._mode_change = None
            if self.mode != mode or not flying:
                return          # gone again (back to MISSION), or landed: nobody took over
            c = CAUSE["datalink_lost"] if link_back else CAUSE["mode_taken"]
            said = (f"switched to {mode} while the link was down" if link_back else
                    f"switched to {mode}, no failsafe reported")
            self._announce(Failsafe(c, said, mode, t))

    def _announce(self, f: Failsafe) -> None:
        self.current = f
        self.history.append(f)
        self.say(f)



def commanded(link, mode: str, now: float) -> bool:
    """The GCS asked for flight mode ``mode`` in the last COMMANDED_WINDOW_S
    (:func:`gcs.session.vehicle_action` notes it on the link)."""
    c = getattr(link, "commanded_mode", None)
    return c is not None and c[0] == mode and now - c[1] < COMMANDED_WINDOW_S
