"""One exception family for smartweldd.

Every error carries what a person needs to fix the problem (the file, the line, the key, the move, the joint)
and the CLI exit code it maps to. Exit codes are documented in README.md:

    0 success · 1 replay differs / generic failure · 2 bad input · 3 infeasible program · 4 controller/link error
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_DIFFERS = 1
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_LINK = 4


class SmartweldError(Exception):
    """Base of every error smartweldd raises on purpose."""

    exit_code = 1


class BadInputError(SmartweldError):
    """A recording, pattern, move list or config that cannot be used. Names the file, line or key."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 key: str | None = None) -> None:
        self.path = path
        self.line = line
        self.key = key
        where = ""
        if path:
            where = f"{path}"
            if line is not None:
                where += f":{line}"
            where += ": "
        if key:
            message = f"{message} (key {key!r})"
        super().__init__(where + message)
        self.message = message


class ConfigError(BadInputError):
    """The config file is malformed or holds an unknown key."""


class RecordingError(BadInputError):
    """A demonstration recording is unusable (missing column, NaN, time not increasing, too short, radians)."""


class PatternError(BadInputError):
    """A workpiece pattern file is unusable."""


class OutputError(SmartweldError):
    """Standard output cannot be written (a closed pipe, a full disk). Exit 1 with one line, no traceback."""

    exit_code = 1


class ProcessingError(SmartweldError):
    """The pipeline could not turn a valid recording into a move list (e.g. no movement at all)."""

    exit_code = EXIT_BAD_INPUT


class InfeasibleError(SmartweldError):
    """The program would leave the joint range, the workspace, the speed limit, or is unreachable/singular.

    ``problems`` lists every :class:`Infeasibility` found, each naming the move and the joint.
    """

    exit_code = EXIT_INFEASIBLE

    def __init__(self, problems: list[Infeasibility]) -> None:
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems[:20])
        more = f"\n  ... and {len(self.problems) - 20} more" if len(self.problems) > 20 else ""
        super().__init__(f"program is infeasible ({len(self.problems)} problem(s)):\n{lines}{more}")


class Infeasibility:
    """One reason a program cannot run: kind is joint_limit | unreachable | singular | workspace | speed."""

    __slots__ = ("detail", "joint", "kind", "limit_deg", "move_index", "value_deg", "workpiece")

    def __init__(self, kind: str, move_index: int, *, joint: int | None = None, value_deg: float | None = None,
                 limit_deg: tuple[float, float] | None = None, workpiece: int | None = None,
                 detail: str = "") -> None:
        self.kind = kind
        self.move_index = move_index
        self.joint = joint
        self.value_deg = value_deg
        self.limit_deg = limit_deg
        self.workpiece = workpiece
        self.detail = detail

    def __str__(self) -> str:
        s = f"move {self.move_index}"
        if self.workpiece is not None:
            s += f" (workpiece {self.workpiece})"
        s += f": {self.kind}"
        if self.joint is not None:
            s += f" on J{self.joint}"
        if self.value_deg is not None:
            s += f" = {self.value_deg:.1f} deg"
        if self.limit_deg is not None:
            s += f" outside [{self.limit_deg[0]:.0f}, {self.limit_deg[1]:.0f}] deg"
        if self.detail:
            s += f" ({self.detail})"
        return s

    def as_dict(self) -> dict[str, object]:
        return {k: getattr(self, k) for k in self.__slots__}


class LinkError(SmartweldError):
    """The controller link failed: connection lost, handshake refused, peer silent.

    Subclasses carry their data as attributes (``endpoint``, ``channel``, the refused command and the
    controller's reason), so callers decide on the type and the fields, never on the text (issue 13).
    ``fatal`` says that reconnecting cannot help.
    """

    exit_code = EXIT_LINK
    fatal = False

    def __init__(self, message: str, *, endpoint: str | None = None, channel: str | None = None) -> None:
        super().__init__(message)
        #: ``host:port`` of the controller channel concerned, if one is
        self.endpoint = endpoint
        #: ``"command"`` or ``"stream"``, if one channel is concerned
        self.channel = channel


class ConnectError(LinkError):
    """A channel could not be connected, or the controller sent no HELLO in time."""


class LinkDownError(LinkError):
    """A command was asked for while the link is down (commands are never queued for a later session)."""


class PeerSilentError(LinkError):
    """No whole valid frame from the controller for ``timeout_s`` on ``channel`` (bytes do not count)."""

    def __init__(self, message: str, *, timeout_s: float, endpoint: str | None = None,
                 channel: str | None = None) -> None:
        super().__init__(message, endpoint=endpoint, channel=channel)
        self.timeout_s = timeout_s


class CommandTimeoutError(LinkError):
    """A command got no answer (ACK, EXEC_DONE, HOME_DONE) within ``timeout_s``."""

    def __init__(self, message: str, *, command: str, timeout_s: float, endpoint: str | None = None,
                 channel: str | None = None) -> None:
        super().__init__(message, endpoint=endpoint, channel=channel)
        self.command = command
        self.timeout_s = timeout_s


class CommandRefusedError(LinkError):
    """The controller answered ``command`` with a refusal: ``status`` (AckStatus name), and the ERROR frame's
    ``code`` (ErrorCode name) and ``move_index`` that said why, when one came."""

    def __init__(self, message: str, *, command: str, status: str, code: str | None = None,
                 move_index: int | None = None, endpoint: str | None = None, channel: str | None = None) -> None:
        super().__init__(message, endpoint=endpoint, channel=channel)
        self.command = command
        self.status = status
        self.code = code
        self.move_index = move_index


class MotionStoppedError(LinkError):
    """The controller stopped while EXECUTE or HOME ran without finishing it: its program is not running
    (a protective stop, a collision, a singularity RAPID cannot catch) or the motors went off. ``reason`` is
    ``"program_stopped"`` or ``"motors_off"``."""

    def __init__(self, message: str, *, reason: str, endpoint: str | None = None) -> None:
        super().__init__(message, endpoint=endpoint)
        self.reason = reason


class IncompatibleControllerError(LinkError):
    """The controller cannot be used by this daemon (another protocol version): fatal, no retry."""

    fatal = True


class ProtocolError(LinkError):
    """The peer sent bytes that do not form a valid frame. The codec raises only this on bad input."""


class StateError(SmartweldError):
    """An event does not apply in the current cell state. The state is unchanged."""

    def __init__(self, state: str, event: str, reason: str) -> None:
        self.state = state
        self.event = event
        self.reason = reason
        super().__init__(f"{event!r} rejected in state {state!r}: {reason}")


class MissingDependencyError(SmartweldError):
    """An optional extra is not installed (e.g. matplotlib for ``smartweldd plot``). Says what to install."""

    exit_code = EXIT_BAD_INPUT


class LocalProtocolError(LinkError):
    """We were asked to send a message the protocol does not allow now (a bug on our side, not the peer's)."""


class VersionMismatchError(ProtocolError):
    """The peer speaks another protocol version: reconnecting will not help, install matching releases."""


class EgmDecodeError(ProtocolError):
    """An EGM datagram that is not usable position feedback (not an EgmRobot, no joints, the wrong count, a
    non-finite value). One bad datagram is counted and ignored: UDP has no connection to drop."""
