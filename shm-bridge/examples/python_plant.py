#!/usr/bin/env python3
"""A plant written from PROTOCOL.md alone, against a running `controller-node`.

It plays one movement with a constant reference velocity over shared memory in
lockstep: publish `PlantState.v1` on `P/plant/state`, wait for the
`JointCommand.v2` with the state's sequence on the blackboard
`P/controller/command`, integrate the ideal plant `q += Ts·u` (PROTOCOL.md §7)
and repeat; then it publishes the `MOVEMENT_END` state and prints every command
as JSON lines, so that a test can compare them with the Rust plant's.

    python3 python_plant.py --prefix P --samples 40 --q 2.0,0.3,-0.4 --ref 0.1,0.0,0.0

Ts and the joint limits are not messages (PROTOCOL.md §9): this example uses
the default robot's Ts = 0.05 s and position limits, given as options.
Needs PyPI `iceoryx2` 0.10.
"""

import argparse
import ctypes
import json
import struct
import sys
import time

import iceoryx2 as iox2

FLAG_MOVEMENT_START = 1 << 0
FLAG_MOVEMENT_END = 1 << 1
MAX_NODES = 8


class PlantState(ctypes.Structure):
    """PROTOCOL.md §3, 96 bytes."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("time_s", ctypes.c_double),
        ("q", ctypes.c_double * 3),
        ("q_dot", ctypes.c_double * 3),
        ("reference_velocity", ctypes.c_double * 3),
        ("movement_id", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "PlantState.v1"


class JointCommand(ctypes.Structure):
    """PROTOCOL.md §3, 72 bytes."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("u", ctypes.c_double * 3),
        ("solve_time_ns", ctypes.c_uint64),
        ("solve_cpu_time_ns", ctypes.c_uint64),
        ("max_constraint_violation", ctypes.c_double),
        ("status", ctypes.c_uint32),
        ("sqp_iterations", ctypes.c_uint32),
        ("qp_iterations", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "JointCommand.v2"


def triple(text: str) -> list:
    values = [float(v) for v in text.split(",")]
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected three comma-separated numbers")
    return values


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", required=True, help="the run prefix P of the controller-node")
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--sample-time", type=float, default=0.05, help="Ts (s) of the robot file")
    parser.add_argument("--q", type=triple, default=[2.0, 0.3, -0.4], help="start q1,q2,q3")
    parser.add_argument("--ref", type=triple, default=[0.1, 0.0, 0.0], help="reference vx,vy,omega")
    parser.add_argument("--q-min", type=triple, default=[0.0, -2.8, -2.8])
    parser.add_argument("--q-max", type=triple, default=[6.0, 2.8, 2.8])
    parser.add_argument("--movement-id", type=int, default=0)
    parser.add_argument("--timeout-s", type=float, default=10.0)
    parser.add_argument(
        "--bits",
        action="store_true",
        help="print each command as `k status bits(u1) bits(u2) bits(u3)` (IEEE-754 as u64)",
    )
    args = parser.parse_args()
    assert ctypes.sizeof(PlantState) == 96 and ctypes.sizeof(JointCommand) == 72

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().name(iox2.NodeName.new(f"{args.prefix}/python-plant")).create(
        iox2.ServiceType.Ipc
    )
    # QoS of PROTOCOL.md §2: it must match what the controller opened.
    states = (
        node.service_builder(iox2.ServiceName.new(f"{args.prefix}/plant/state"))
        .publish_subscribe(PlantState)
        .enable_safe_overflow(True)
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .subscriber_max_borrowed_samples(1)
        .max_publishers(2)
        .max_subscribers(4)
        .max_nodes(MAX_NODES)
        .open_or_create()
    )
    publisher = states.publisher_builder().create()

    # The controller creates the board; a plant only opens it (§2).
    deadline = time.monotonic() + args.timeout_s
    while True:
        try:
            board = (
                node.service_builder(iox2.ServiceName.new(f"{args.prefix}/controller/command"))
                .blackboard_opener(ctypes.c_uint32)
                .max_readers(4)
                .max_nodes(MAX_NODES)
                .open()
            )
            break
        except Exception:  # the controller has not created it yet
            if time.monotonic() > deadline:
                print("python_plant: no command board: is controller-node running?", file=sys.stderr)
                return 2
            time.sleep(0.01)
    reader = board.reader_builder().create()
    entry = reader.entry(ctypes.c_uint32(0), JointCommand)

    q = list(args.q)
    sequence = 0
    for k in range(args.samples + 1):
        end = k == args.samples
        state = PlantState(
            sequence=sequence,
            time_s=k * args.sample_time,
            q=(ctypes.c_double * 3)(*q),
            q_dot=(ctypes.c_double * 3)(0.0, 0.0, 0.0),
            reference_velocity=(ctypes.c_double * 3)(*args.ref),
            movement_id=args.movement_id,
            flags=(FLAG_MOVEMENT_START if k == 0 else 0) | (FLAG_MOVEMENT_END if end else 0),
        )
        # A subscriber may connect late: wait until the controller sees us.
        publisher.update_connections()
        publisher.send_copy(state)
        if end:
            break  # no command answers MOVEMENT_END
        deadline = time.monotonic() + args.timeout_s
        while True:
            command = entry.get().decode_as(JointCommand)
            if command.sequence == sequence:
                break
            if time.monotonic() > deadline:
                print(f"python_plant: no command for sample {k}", file=sys.stderr)
                return 3
            time.sleep(0.0001)
        u = [command.u[j] for j in range(3)]
        if args.bits:
            bits = [struct.unpack("<Q", struct.pack("<d", v))[0] for v in u]
            print(k, command.status, *bits)
        else:
            print(json.dumps({"k": k, "q": q, "u": u, "status": command.status}))
        # The ideal plant, clamped to the joint limits (§7).
        q = [
            min(max(q[j] + args.sample_time * u[j], args.q_min[j]), args.q_max[j])
            for j in range(3)
        ]
        sequence += 1
    if not args.bits:
        print(json.dumps({"final_q": q}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
