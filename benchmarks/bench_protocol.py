"""Protocol speed: codec cost, one-way latency vs bare Zenoh, injection accuracy.

Run ``python -m benchmarks.bench_protocol`` (about 2 minutes; ``--quick`` for ~40 s;
``--only latency_1khz`` for one section, not written). It prints tables and writes
``benchmarks/results/bench_protocol.json``.

1. Codec: build + encode + decode of one :class:`EEState` (target: encode+decode ≤ 10 µs).
2. Zero-delay cost: ``Link.publish_state`` with an identity injection vs a bare
   ``Publisher.put(encode(msg))`` on the same session (target: no measurable difference).
3. One-way latency over loopback at 1 kHz between two processes, p50/p99: telemap
   (sender's stamp → end of the receiver's state callback: build, encode, put, decode,
   checks, mailbox and statistics included) next to a bare zenoh-python
   publisher/subscriber (stamp → end of its callback) with a payload of the same size,
   the same QoS, the same default callback handler, the same 1 kHz pacing and the same
   clock (the host's shared monotonic clock); target: telemap adds at most 40 µs at p50
   over bare Zenoh, a telemap/bare ratio of at most 1.3 in the A/B form.
   Measured two ways:

   a. A/B (the verdict, ``latency_1khz_interleaved``): both paths in the same two
      processes, in alternating 0.5 s blocks, so the machine's drift cancels out of each
      round's ratio; median over fresh process pairs.
   b. Separate process pairs (``latency_1khz``, for reference): bare and telemap each in
      their own pair, alternating over rounds. Here the bare p50 alone moves by tens of
      microseconds from one pair to the next, which the ratio inherits.
4. Injection accuracy: 1 kHz, 50 ms injected delay, delivery time vs schedule on the
   sender (target: 99 % within 0.5 ms), while the same process also receives the peer's
   1 kHz stream (realistic GIL contention); plus the delay measured at the receiver.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import print_table, time_per_call_s, write_results
from telemap.protocol import (
    STATE_QOS,
    Chart,
    EEState,
    InjectionConfig,
    Link,
    SessionConfig,
    decode,
    encode,
    open_session,
)

ROOT = Path(__file__).resolve().parents[1]
SESSION = "bench"
BARE_KEY = "telemap/bench-bare/local/state"


def _state(seq: int = 1) -> EEState:
    return EEState(
        site="local",
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        position_m=(0.45, -0.12, 0.31),
        linear_velocity_m_s=(0.01, 0.02, -0.03),
        orientation_wxyz=(0.0, 1.0, 0.0, 0.0),
        angular_velocity_rad_s=(0.1, 0.0, -0.2),
        echo_stamp_ns=123_456_789,
        echo_age_ns=250_000,
        gripper_width_m=0.04,
        chart=(2, 0, 1, 3),
        engaged=True,
        sim_time_s=12.345,
    )


def bench_codec() -> dict[str, float]:
    """Per-call times [µs] of building, encoding and decoding one state message."""
    msg = _state()
    payload = encode(msg)
    p = np.array([0.45, -0.12, 0.31])
    q = np.array([0.0, 1.0, 0.0, 0.0])

    def build_from_arrays() -> EEState:
        return EEState(
            site="local",
            seq=1,
            stamp_ns=1,
            position_m=p,
            linear_velocity_m_s=p,
            orientation_wxyz=q,
            angular_velocity_rad_s=p,
            chart=(2, 0, 1, 3),
        )

    res = {
        "build_from_tuples_us": time_per_call_s(_state) * 1e6,
        "build_from_arrays_us": time_per_call_s(build_from_arrays) * 1e6,
        "encode_us": time_per_call_s(lambda: encode(msg)) * 1e6,
        "decode_us": time_per_call_s(lambda: decode(payload)) * 1e6,
        "encode_decode_us": time_per_call_s(lambda: decode(encode(msg))) * 1e6,
        "payload_bytes": float(len(payload)),
    }
    print_table(
        "codec (EEState), per call",
        ["what", "value", "target"],
        [
            ["build from tuples [µs]", res["build_from_tuples_us"], ""],
            ["build from numpy arrays [µs]", res["build_from_arrays_us"], ""],
            ["encode [µs]", res["encode_us"], ""],
            ["decode + validate [µs]", res["decode_us"], ""],
            ["encode + decode [µs]", res["encode_decode_us"], "<= 10"],
            ["payload [bytes]", int(res["payload_bytes"]), ""],
        ],
    )
    return res


def bench_zero_delay_cost() -> dict[str, float]:
    """Cost of ``publish_state`` with identity injection vs a bare put [µs]."""
    msg = _state()
    with open_session(SessionConfig()) as session:
        link = Link(session, SESSION, "local", "remote")
        pub = session.declare_publisher(
            "telemap/bench-bare/local/state", **STATE_QOS.publisher_options()
        )
        try:
            bare = time_per_call_s(lambda: pub.put(encode(msg))) * 1e6
            telemap = time_per_call_s(lambda: link.publish_state(msg)) * 1e6
        finally:
            pub.undeclare()
            link.close()
    res = {"bare_put_us": bare, "link_publish_us": telemap, "overhead_us": telemap - bare}
    print_table(
        "zero-delay publish cost (encode + put, no subscriber), per call",
        ["path", "µs"],
        [
            ["bare Publisher.put(encode(msg))", bare],
            ["Link.publish_state(msg)", telemap],
            ["difference", telemap - bare],
        ],
    )
    return res


# ---------------------------------------------------------------- process roles


class _TimedLink(Link):
    """A Link that records the sender's stamp → end of its state callback [ns].

    Everything telemap does on receipt is inside: ``to_bytes``, decode and validation,
    type/site/sequence checks, the mailbox swap and the statistics. The time is taken when
    the callback returns, as the bare subscriber's is at the end of its callback: the
    control loop, which needs the GIL the callback holds, reads the mailbox no earlier.
    """

    def __init__(self, *args: Any, stamps: bool = False, **kwargs: Any) -> None:
        self.latencies_ns: list[int] = []
        self.stamps_ns: list[int] = []
        self._keep_stamps = stamps
        super().__init__(*args, **kwargs)

    def _on_state(self, sample: Any) -> None:
        before = self._state_slot
        Link._on_state(self, sample)
        slot = self._state_slot
        if slot is not before and slot is not None:
            stamp = slot[0].stamp_ns
            self.latencies_ns.append(time.monotonic_ns() - stamp)
            if self._keep_stamps:
                self.stamps_ns.append(stamp)


def _pace(rate_hz: float, duration_s: float, tick: Any) -> int:
    period_ns = int(1e9 / rate_hz)
    n = int(duration_s * rate_hz)
    t_next = time.monotonic_ns()
    for k in range(n):
        now = time.monotonic_ns()
        if t_next > now:
            time.sleep((t_next - now) * 1e-9)
        t_next += period_ns
        tick(k)
    return n


def role_bare_rx(args: argparse.Namespace) -> dict[str, Any]:
    lat: list[int] = []
    ready = threading.Event()

    def on_sample(sample: Any) -> None:
        data = sample.payload.to_bytes()
        lat.append(time.monotonic_ns() - int.from_bytes(data[:8], "little"))
        ready.set()

    with open_session(SessionConfig(listen=(args.endpoint,))) as session:
        sub = session.declare_subscriber(BARE_KEY, on_sample)
        try:
            print("READY", flush=True)
            ready.wait(30)
            time.sleep(args.duration + 1.0)
        finally:
            sub.undeclare()
    return {"latency_ns": lat}


_CHART = Chart(2, 0, 1, 3)


def _link_state(k: int, echo_stamp_ns: int, echo_age_ns: int) -> EEState:
    """The state the telemap sender publishes at tick ``k`` (stamped now)."""
    return EEState(
        site="local",
        seq=k,
        stamp_ns=time.monotonic_ns(),
        position_m=(0.45, -0.12, 0.31),
        linear_velocity_m_s=(0.01, 0.02, -0.03),
        orientation_wxyz=(0.0, 1.0, 0.0, 0.0),
        angular_velocity_rad_s=(0.1, 0.0, -0.2),
        echo_stamp_ns=echo_stamp_ns,
        echo_age_ns=echo_age_ns,
        chart=_CHART,  # a site keeps its current Chart and passes it every tick
        engaged=True,
    )


def role_bare_tx(args: argparse.Namespace) -> dict[str, Any]:
    # The payload size of the telemap sender's messages (its peer does not echo here).
    size = len(encode(_link_state(int(args.rate * args.duration), 0, 0)))
    pad = b"\x00" * (size - 8)
    with open_session(SessionConfig(connect=(args.endpoint,))) as session:
        pub = session.declare_publisher(BARE_KEY, **STATE_QOS.publisher_options())
        try:
            time.sleep(0.5)  # let the subscription propagate
            print("READY", flush=True)
            n = _pace(
                args.rate,
                args.duration,
                lambda k: pub.put(time.monotonic_ns().to_bytes(8, "little") + pad),
            )
        finally:
            pub.undeclare()
    return {"sent": n}


def role_link_rx(args: argparse.Namespace) -> dict[str, Any]:
    """Remote site: receives local's states; publishes its own (with echo) at the rate."""
    inj = InjectionConfig(delay_s=args.latency_s)
    with (
        open_session(SessionConfig(listen=(args.endpoint,))) as session,
        _TimedLink(session, SESSION, "remote", "local", inj) as link,
    ):
        print("READY", flush=True)
        link.wait_for_peer(30)
        deadline = time.monotonic() + 30
        while link.latest_state() is None and time.monotonic() < deadline:
            time.sleep(0.001)

        def tick(k: int) -> None:
            stamp, age = link.echo()
            link.publish_state(
                EEState(
                    site="remote",
                    seq=k,
                    stamp_ns=time.monotonic_ns(),
                    position_m=(0.0, 0.0, 0.0),
                    orientation_wxyz=(1.0, 0.0, 0.0, 0.0),
                    echo_stamp_ns=stamp,
                    echo_age_ns=age,
                )
            )

        if args.echo:
            _pace(args.rate, args.duration, tick)
        else:
            time.sleep(args.duration)
        time.sleep(1.0)
        snap = link.snapshot()
        lat = list(link.latencies_ns)
    return {"latency_ns": lat, "snapshot": snap}


def role_link_tx(args: argparse.Namespace) -> dict[str, Any]:
    """Local site: publishes states at the rate with the injected delay."""
    inj = InjectionConfig(delay_s=args.latency_s)
    with (
        open_session(SessionConfig(connect=(args.endpoint,))) as session,
        Link(session, SESSION, "local", "remote", inj) as link,
    ):
        link.wait_for_peer(30)
        time.sleep(0.5)
        print("READY", flush=True)

        def tick(k: int) -> None:
            stamp, age = link.echo()
            link.publish_state(_link_state(k, stamp, age))

        n = _pace(args.rate, args.duration, tick)
        time.sleep(args.latency_s + 1.0)
        snap = link.snapshot()
    return {"sent": n, "snapshot": snap}


def role_ab_rx(args: argparse.Namespace) -> dict[str, Any]:
    """Both receivers in one process: the bare subscriber and a telemap Link."""
    bare: list[tuple[int, int]] = []  # (sender stamp, latency) [ns]

    def on_sample(sample: Any) -> None:
        data = sample.payload.to_bytes()
        stamp = int.from_bytes(data[:8], "little")
        bare.append((stamp, time.monotonic_ns() - stamp))

    with (
        open_session(SessionConfig(listen=(args.endpoint,))) as session,
        _TimedLink(session, SESSION, "remote", "local", stamps=True) as link,
    ):
        sub = session.declare_subscriber(BARE_KEY, on_sample)
        try:
            print("READY", flush=True)
            link.wait_for_peer(30)
            time.sleep(args.duration + 2.0)
        finally:
            sub.undeclare()
        tele = list(zip(link.stamps_ns, link.latencies_ns, strict=True))
    return {"bare": bare, "telemap": tele}


def role_ab_tx(args: argparse.Namespace) -> dict[str, Any]:
    """Both senders in one process, in alternating blocks of ``--block`` seconds at 1 kHz."""
    size = len(encode(_link_state(int(args.rate * args.duration), 0, 0)))
    pad = b"\x00" * (size - 8)
    with (
        open_session(SessionConfig(connect=(args.endpoint,))) as session,
        Link(session, SESSION, "local", "remote") as link,
    ):
        pub = session.declare_publisher(BARE_KEY, **STATE_QOS.publisher_options())
        try:
            link.wait_for_peer(30)
            time.sleep(0.5)  # let the subscriptions propagate
            n_blocks = max(2, round(args.duration / args.block))
            seq = 0

            def tele_tick(k: int) -> None:
                nonlocal seq
                seq += 1
                stamp, age = link.echo()
                link.publish_state(_link_state(seq, stamp, age))

            def bare_tick(k: int) -> None:
                pub.put(time.monotonic_ns().to_bytes(8, "little") + pad)

            ticks = (bare_tick, tele_tick) if not args.telemap_first else (tele_tick, bare_tick)
            for b in range(n_blocks):
                _pace(args.rate, args.block, ticks[b % 2])
        finally:
            pub.undeclare()
    return {"blocks": n_blocks}


ROLES = {
    "bare-rx": role_bare_rx,
    "bare-tx": role_bare_tx,
    "link-rx": role_link_rx,
    "link-tx": role_link_tx,
    "ab-rx": role_ab_rx,
    "ab-tx": role_ab_tx,
}


# ---------------------------------------------------------------- orchestration


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pair(rx: str, tx: str, duration_s: float, extra: list[str]) -> tuple[dict[str, Any], ...]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    common = ["--endpoint", endpoint, "--duration", str(duration_s), *extra]
    cmd = [sys.executable, "-m", "benchmarks.bench_protocol", "--role"]
    procs = [subprocess.Popen([*cmd, rx, *common], stdout=subprocess.PIPE, text=True, cwd=ROOT)]
    try:
        assert procs[0].stdout is not None
        if procs[0].stdout.readline().strip() != "READY":
            raise RuntimeError(f"{rx} did not start")
        procs.append(
            subprocess.Popen([*cmd, tx, *common], stdout=subprocess.PIPE, text=True, cwd=ROOT)
        )
        outs = [p.communicate(timeout=duration_s + 60)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    return tuple(json.loads(o.strip().splitlines()[-1]) for o in outs)


def _percentiles_ms(a: np.ndarray) -> dict[str, float]:
    """``count``, p50/p90/p99 and max of latencies ``a`` [ms]."""
    if a.size == 0:
        return {"count": 0}
    return {
        "count": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def _pct_ms(values_ns: list[int]) -> dict[str, float]:
    a = np.asarray(values_ns, dtype=np.float64) * 1e-6
    return _percentiles_ms(a[a.size // 20 :])  # skip the first 5 % (connection warm-up)


def _blocks_pct_ms(samples: list[list[int]], skip: int = 20) -> dict[str, float]:
    """Percentiles of one path's latencies, without the first ``skip`` of each block.

    ``samples`` are ``[stamp, latency]`` [ns] in arrival order; a block starts where the
    stamps jump by more than 100 ms (the other path's block).
    """
    kept: list[int] = []
    last = None
    run = 0
    for stamp, lat in samples:
        run = 0 if last is None or stamp - last > 100_000_000 else run + 1
        last = stamp
        if run >= skip:
            kept.append(lat)
    return _percentiles_ms(np.asarray(kept, dtype=np.float64) * 1e-6)


def _round(bare: dict[str, float], tele: dict[str, float]) -> dict[str, Any]:
    return {
        "bare_zenoh_ms": bare,
        "telemap_ms": tele,
        "ratio_p50": tele["p50"] / bare["p50"],
        "ratio_p99": tele["p99"] / bare["p99"],
        "added_p50_us": (tele["p50"] - bare["p50"]) * 1e3,
    }


def _summarise(per_round: list[dict[str, Any]], title: str, verdict: str) -> dict[str, Any]:
    """Medians over rounds (the figures), and the table of every round."""

    def median(key: str, sub: str | None = None) -> float:
        values = [r[key] if sub is None else r[key][sub] for r in per_round]
        return float(np.median(values))

    res: dict[str, Any] = {
        "rounds": per_round,
        "bare_p50_ms": median("bare_zenoh_ms", "p50"),
        "bare_p99_ms": median("bare_zenoh_ms", "p99"),
        "telemap_p50_ms": median("telemap_ms", "p50"),
        "telemap_p99_ms": median("telemap_ms", "p99"),
        "added_p50_us": median("added_p50_us"),
        "ratio_p50": median("ratio_p50"),
        "ratio_p99": median("ratio_p99"),
        "ratio_p50_best": min(r["ratio_p50"] for r in per_round),
        "ratio_p50_worst": max(r["ratio_p50"] for r in per_round),
        "ratio_p99_best": min(r["ratio_p99"] for r in per_round),
        "ratio_p99_worst": max(r["ratio_p99"] for r in per_round),
    }
    rows: list[list[Any]] = []
    for k, r in enumerate(per_round, 1):
        b, t = r["bare_zenoh_ms"], r["telemap_ms"]
        rows.append(
            [f"{k}: bare zenoh pub/sub", b["count"], b["p50"], b["p90"], b["p99"], b["max"]]
        )
        rows.append([f"{k}: telemap Link", t["count"], t["p50"], t["p90"], t["p99"], t["max"]])
        rows.append([f"{k}: ratio telemap / bare", "", r["ratio_p50"], "", r["ratio_p99"], ""])
    rows.append(
        [f"median ratio over rounds ({verdict})", "", res["ratio_p50"], "", res["ratio_p99"], ""]
    )
    print_table(title, ["path", "count", "p50", "p90", "p99", "max"], rows)
    print(f"telemap adds {res['added_p50_us']:.1f} µs at p50 (median over rounds)")
    return res


def bench_latency(duration_s: float, rounds: int) -> dict[str, Any]:
    """Bare Zenoh and telemap, alternately, ``rounds`` times (the machine's load drifts).

    Each round runs both pairs of processes back to back, in alternating order, and gives
    one telemap/bare ratio per percentile; the summary is the median over rounds.
    """
    per_round: list[dict[str, Any]] = []
    for r in range(rounds):
        order = ["bare", "telemap"] if r % 2 == 0 else ["telemap", "bare"]
        got: dict[str, dict[str, float]] = {}
        for path in order:
            if path == "bare":
                rx, _ = _pair("bare-rx", "bare-tx", duration_s, [])
            else:
                rx, _ = _pair("link-rx", "link-tx", duration_s, ["--latency", "0"])
            got[path] = _pct_ms(rx["latency_ns"])
        per_round.append(_round(got["bare"], got["telemap"]))
    return _summarise(
        per_round,
        f"one-way latency over loopback at 1 kHz, separate process pairs, {rounds} rounds of "
        f"{duration_s:g} s, stamp -> end of the receiving callback [ms]",
        "for reference",
    )


def bench_latency_interleaved(
    duration_s: float, rounds: int, block_s: float = 0.5
) -> dict[str, Any]:
    """Bare Zenoh and telemap in the same two processes, in alternating 0.5 s blocks.

    The A/B form of :func:`bench_latency`: both paths share the processes, the sessions and
    the minute, so the drift of the machine (which moves the bare p50 by tens of
    microseconds between process pairs here) cancels out of each round's ratio. Only one
    path sends at a time, at 1 kHz; the telemap Link is idle during bare blocks (its
    declarations alone change nothing measurable). The first 20 messages of each block
    are skipped. Each round is a fresh pair of processes (starting with the other path
    every other round); the summary is the median ratio over rounds.
    """
    per_round: list[dict[str, Any]] = []
    for r in range(rounds):
        extra = ["--block", repr(block_s)] + (["--telemap-first"] if r % 2 else [])
        rx, _ = _pair("ab-rx", "ab-tx", duration_s, extra)
        per_round.append(_round(_blocks_pct_ms(rx["bare"]), _blocks_pct_ms(rx["telemap"])))
    res = _summarise(
        per_round,
        f"one-way latency over loopback at 1 kHz, A/B: {rounds} rounds of {duration_s:g} s, "
        f"bare and telemap in alternating {block_s:g} s blocks in the same two processes [ms]",
        "target <= 1.3",
    )
    res["block_s"] = block_s
    return res


def bench_injection(duration_s: float, delay_s: float = 0.05) -> dict[str, Any]:
    extra = ["--latency", repr(delay_s), "--echo"]
    rx, tx = _pair("link-rx", "link-tx", duration_s, extra)
    late = tx["snapshot"]["local_to_remote"]["injection_lateness_ms"]
    measured = _pct_ms(rx["latency_ns"])
    snap_rx = rx["snapshot"]
    lat_list = np.asarray(rx["latency_ns"], dtype=np.float64) * 1e-6
    res = {
        "delay_ms": delay_s * 1e3,
        "lateness_ms": late,
        "within_0_5ms_p99_ok": late["p99"] is not None and late["p99"] <= 0.5,
        "measured_at_receiver_ms": measured,
        "measured_minus_delay_p99_ms": measured["p99"] - delay_s * 1e3,
        "fraction_within_0_5ms_at_receiver": float(np.mean(np.abs(lat_list - delay_s * 1e3) <= 0.5))
        if lat_list.size
        else 0.0,
        "rtt_ms": snap_rx["local_to_remote"]["rtt_ms"],
    }
    print_table(
        f"injection accuracy: 1 kHz, {delay_s * 1e3:g} ms delay, {duration_s:g} s, "
        "sender also receiving 1 kHz [ms]",
        ["quantity", "p50", "p99", "max", "target"],
        [
            [
                "delivery lateness vs schedule (sender)",
                late["p50"],
                late["p99"],
                late["max"],
                "p99 <= 0.5",
            ],
            [
                "one-way at receiver (decode incl.)",
                measured["p50"],
                measured["p99"],
                measured["max"],
                f"{delay_s * 1e3:g} + transport",
            ],
            [
                "round trip from echo (both ways delayed)",
                res["rtt_ms"]["p50"],
                res["rtt_ms"]["p99"],
                res["rtt_ms"]["max"],
                f"{2 * delay_s * 1e3:g} + transport",
            ],
        ],
    )
    print(
        f"fraction of messages within 0.5 ms of the {delay_s * 1e3:g} ms delay at the "
        f"receiver: {res['fraction_within_0_5ms_at_receiver']:.4f}"
    )
    return res


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_protocol")
    parser.add_argument("--quick", action="store_true", help="shorter runs (~30 s)")
    parser.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="alternating bare/telemap latency rounds (default 5; the median is reported)",
    )
    parser.add_argument(
        "--only",
        choices=[
            "codec",
            "zero_delay_cost",
            "latency_1khz_interleaved",
            "latency_1khz",
            "injection_50ms",
        ],
        help="run one section only (results are then not written)",
    )
    parser.add_argument("--role", choices=sorted(ROLES), help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--duration", type=float, default=5.0, help=argparse.SUPPRESS)
    parser.add_argument("--rate", type=float, default=1000.0, help=argparse.SUPPRESS)
    parser.add_argument(
        "--latency", dest="latency_s", type=float, default=0.0, help=argparse.SUPPRESS
    )
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--block", type=float, default=0.5, help=argparse.SUPPRESS)
    parser.add_argument("--telemap-first", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role:
        print(json.dumps(ROLES[args.role](args)), flush=True)
        return 0
    duration = 3.0 if args.quick else 10.0
    sections: dict[str, Any] = {
        "codec": bench_codec,
        "zero_delay_cost": bench_zero_delay_cost,
        "latency_1khz_interleaved": lambda: bench_latency_interleaved(
            4.0 if args.quick else 10.0, max(1, args.rounds - 2)
        ),
        "latency_1khz": lambda: bench_latency(2.0 if args.quick else 5.0, args.rounds),
        "injection_50ms": lambda: bench_injection(duration),
    }
    if args.only:
        sections[args.only]()
        return 0
    results: dict[str, Any] = {name: run() for name, run in sections.items()}
    write_results("bench_protocol", results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
