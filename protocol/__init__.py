"""The wire between the two sites: messages, msgpack codec, Zenoh transport, injection.

Public API (everything a site, the demo or an experiment needs)::

    from telemap.protocol import (
        EEState, ObjectSet, Command, CommandKind, Chart,   # messages (frozen, validated)
        encode, decode, ProtocolError,                      # codec
        decode_state, decode_objects, decode_command,       # one typed decoder per stream
        SessionConfig, open_session,                        # Zenoh session
        add_session_arguments, session_config_from_args,    # --mode/--connect/--listen/...
        InjectionConfig, add_injection_arguments,           # --latency/--jitter/--loss/...
        injection_config_from_args, DelayLine,
        Link, publish_command,                              # per-site transport + stats
        Lockstep,                                           # the lockstep clock's wire
    )

Modules: :mod:`~protocol.messages` (the state in :mod:`~protocol.state`, what all messages
share in :mod:`~protocol.schema`, the per-field checks in :mod:`~protocol.fields`),
:mod:`~protocol.codec`, :mod:`~protocol.keys`
(key expressions and their QoS), :mod:`~protocol.session`, :mod:`~protocol.injection`
(the model), :mod:`~protocol.injection_args` (its command-line options),
:mod:`~protocol.scheduler` (real-time delivery thread), :mod:`~protocol.stats`,
:mod:`~protocol.tracker` (which messages of a stream are accepted), :mod:`~protocol.link`
(sending in :mod:`~protocol.outbox`, receiving in :mod:`~protocol.inbox`),
:mod:`~protocol.lockstep` (frames and conservative synchronisation in ticks),
:mod:`~telemap.cli.router` (the ``telemap router`` subcommand).
Zenoh itself is imported only when a session or link is used.
"""

from telemap.protocol.codec import (
    DECODE_REASONS,
    MAX_MESSAGE_BYTES,
    decode,
    decode_command,
    decode_objects,
    decode_state,
    encode,
)
from telemap.protocol.commands import publish_command
from telemap.protocol.errors import ProtocolError
from telemap.protocol.inbox import MAX_PENDING_COMMANDS
from telemap.protocol.injection import DelayLine, InjectionConfig, Injector
from telemap.protocol.injection_args import (
    add_injection_arguments,
    injection_config_from_args,
    injection_config_from_strings,
    parse_outage,
)
from telemap.protocol.keys import (
    COMMAND_QOS,
    OBJECTS_QOS,
    STATE_QOS,
    command_key,
    liveliness_key,
    objects_key,
    state_key,
)
from telemap.protocol.link import Link
from telemap.protocol.lockstep import Lockstep
from telemap.protocol.messages import (
    MAX_OBJECTS,
    NO_CHART,
    QUATERNION_TOLERANCE,
    SCHEMA_VERSION,
    SITES,
    Chart,
    Command,
    CommandKind,
    EEState,
    Message,
    ObjectSet,
    Site,
    new_incarnation,
)
from telemap.protocol.scheduler import DelayedSender
from telemap.protocol.session import SessionConfig, open_session
from telemap.protocol.session_args import add_session_arguments, session_config_from_args
from telemap.protocol.stats import LinkStats

__all__ = [
    "COMMAND_QOS",
    "DECODE_REASONS",
    "MAX_MESSAGE_BYTES",
    "MAX_OBJECTS",
    "MAX_PENDING_COMMANDS",
    "NO_CHART",
    "OBJECTS_QOS",
    "QUATERNION_TOLERANCE",
    "SCHEMA_VERSION",
    "SITES",
    "STATE_QOS",
    "Chart",
    "Command",
    "CommandKind",
    "DelayLine",
    "DelayedSender",
    "EEState",
    "InjectionConfig",
    "Injector",
    "Link",
    "LinkStats",
    "Lockstep",
    "Message",
    "ObjectSet",
    "ProtocolError",
    "SessionConfig",
    "Site",
    "add_injection_arguments",
    "add_session_arguments",
    "command_key",
    "decode",
    "decode_command",
    "decode_objects",
    "decode_state",
    "encode",
    "injection_config_from_args",
    "injection_config_from_strings",
    "liveliness_key",
    "new_incarnation",
    "objects_key",
    "open_session",
    "parse_outage",
    "publish_command",
    "session_config_from_args",
    "state_key",
]
