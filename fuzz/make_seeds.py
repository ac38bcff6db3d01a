#!/usr/bin/env python3
"""Writes the binary seed inputs of fuzz/corpus/ (standard library only).

The text seeds (TOML, CSV, JSON lines) are plain files written by hand or by
the tuner and are committed as they are; this script writes the inputs whose
layout is that of a fuzz target's own byte reader (fuzz/src/lib.rs,
`Cursor`) or a binary format: ESDF tables, message sequences and postcard
messages. Run it from anywhere: `python3 fuzz/make_seeds.py`.
"""

import math
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
CORPUS = os.path.join(HERE, "corpus")


def write(target, name, data):
    folder = os.path.join(CORPUS, target)
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, name), "wb") as f:
        f.write(data)


# --- Cursor encodings (fuzz/src/lib.rs) -------------------------------------


def u8(v):
    return struct.pack("<B", v)


def u16(v):
    return struct.pack("<H", v)


def u32(v):
    return struct.pack("<I", v)


def u64(v):
    return struct.pack("<Q", v)


def f64_raw(v):
    """`Cursor::f64` with tag 0: the raw bits."""
    return u8(0) + struct.pack("<d", v)


def f64_milli(v):
    """`Cursor::f64` with tag 2: an i16 in thousandths."""
    return u8(2) + struct.pack("<h", int(round(v * 1000)))


def f64x3_milli(v):
    return b"".join(f64_milli(x) for x in v)


# --- ESDF tables (controller/src/esdf.rs, format version 1) -----------------


def esdf_header(dims, origin, voxel):
    out = b"MPCESDF\0" + u32(1) + u32(1)
    out += b"".join(u32(d) for d in dims) + u32(0)
    out += b"".join(struct.pack("<d", o) for o in origin)
    out += struct.pack("<d", voxel)
    assert len(out) == 64
    return out


def esdf_table(dims, origin, voxel, field):
    nx, ny, nz = dims
    values = b""
    for iz in range(nz):
        for iy in range(ny):
            for ix in range(nx):
                p = [origin[0] + ix * voxel, origin[1] + iy * voxel, origin[2] + iz * voxel]
                values += struct.pack("<f", field(p))
    content = esdf_header(dims, origin, voxel) + values
    return content + u32(zlib.crc32(content) & 0xFFFFFFFF)


def ball(centre, radius):
    return lambda p: math.dist(p, centre) - radius


def esdf_seeds():
    t = "esdf_table"
    a = esdf_table([3, 3, 3], [0.0, 0.0, 0.0], 0.5, ball([0.5, 0.5, 0.5], 0.3))
    b = esdf_table([4, 2, 1], [-1.0, 2.0, 0.9], 0.05, lambda p: p[0] + 0.1)
    c = esdf_table([1, 1, 1], [0.0, 0.0, 0.0], 1.0, lambda p: 2.0)
    d = esdf_table([5, 4, 3], [1.0, 4.0, 0.5], 0.25, ball([1.5, 4.5, 0.8], 0.4))
    write(t, "raw-3x3x3-ball", u8(0) + a)
    write(t, "raw-4x2x1-plane", u8(0) + b)
    write(t, "raw-1x1x1", u8(0) + c)
    write(t, "raw-truncated-header", u8(0) + a[:40])
    # Mode 1 recomputes the trailer: a table with a wrong checksum and one
    # with a NaN value.
    write(t, "crc-fixed-5x4x3", u8(1) + d[:-4] + b"\0\0\0\0")
    nan = bytearray(a)
    nan[64 + 4 * 13 : 64 + 4 * 14] = struct.pack("<f", float("nan"))
    write(t, "crc-fixed-nan-value", u8(1) + bytes(nan))
    # Mode 2: dims (u8 each, 1 + v % 8), origin and voxel size, the values,
    # then query points (a flag byte and three Cursor floats) and the sphere
    # heights of the layers (one byte per sphere).
    framed = u8(2) + u8(2) + u8(3) + u8(1)
    framed += f64_raw(0.0) + f64_raw(0.0) + f64_raw(0.8) + f64_raw(0.5)
    framed += b"".join(struct.pack("<f", 0.1 * i - 0.5) for i in range(3 * 4 * 2))
    for point in ([0.5, 0.5, 0.5], [-3.0, 10.0, 0.2], [1.0, 1.5, 0.0]):
        framed += u8(0) + f64x3_milli(point)
    framed += u8(1) + f64_raw(float("inf")) + f64_raw(0.0) + f64_raw(1e300)
    framed += bytes(range(12))
    write(t, "framed-3x4x2-points", framed)


# --- Shared-memory messages (fuzz_targets/shm_messages.rs) -------------------


def plant_state(seq, q, q_dot, ref, flags, movement=1, time=0.0):
    return (
        u64(seq)
        + f64_raw(time)
        + b"".join(f64_raw(x) for x in q)
        + b"".join(f64_raw(x) for x in q_dot)
        + f64x3_milli(ref)
        + u32(movement)
        + u32(flags)
    )


def config_request(np_, nc, weights, c1, c2, alpha):
    return (
        u8(1)
        + u8(np_)
        + u8(nc)
        + b"".join(f64_raw(w) for w in weights)
        + f64_raw(c1)
        + f64_raw(c2)
        + f64_raw(alpha)
    )


START, END = 1, 2


def shm_seeds():
    t = "shm_messages"
    q = [3.0, 0.4, -0.8]
    # Actuator: ideal. A movement from the middle of the limits, two
    # segments; the controller's answers for three samples; a configuration
    # during the movement; a fuzzed command; a state flagged END.
    movement = (
        u8(2) + u32(7) + u8(0) + u8(128) + u8(140) + u8(100)
        + u8(2)
        + u8(0) + u8(2) + f64x3_milli([0.05, 0.0, 0.0])
        + u8(0) + u8(3) + f64x3_milli([0.0, -0.05, 0.1])
        + u8(0)
    )
    answer = u8(3) + u8(2) + u64(1000)
    command = (
        u8(4) + u8(0)
        + u64(2) + f64x3_milli([0.1, -0.2, 5.0])
        + u64(100) + u64(90) + f64_raw(0.0)
        + u32(0) + u32(3) + u32(10) + u32(0)
        + u64(2000)
    )
    config = u8(1) + config_request(25, 13, [1.0, 1.0, 1.0], 5.0, 20.0, 0.5)
    ops = movement + answer + answer + config + command + answer
    ops += u8(0) + plant_state(9, q, [0.0] * 3, [0.0] * 3, END)
    ops += config
    write(t, "movement-and-answers", u8(0) + ops)
    states = u8(0) + plant_state(1, q, [0.0] * 3, [0.1, 0.0, 0.0], START)
    states += u8(0) + plant_state(2, [3.0, float("nan"), 0.0], [0.0] * 3, [0.0] * 3, 0)
    states += u8(0) + plant_state(3, q, [float("inf"), 0.0, 0.0], [0.0] * 3, 0)
    states += u8(1) + config_request(30, 13, [1.0, 1.0, 1.0], 5.0, 20.0, 1.5)
    states += u8(0) + plant_state(4, q, [0.0] * 3, [0.0] * 3, END)
    states += u8(1) + config_request(41, 13, [1.0, 1.0, 1.0], 5.0, 20.0, 0.5)
    write(t, "states-and-configs", u8(1) + states)
    replies = u8(5) + u32(0) + u32(1) + b"c_2 must be > 0".ljust(120, b"\0")
    replies += u8(5) + u32(7) + u32(99) + bytes(range(0x80, 0xF8))
    replies += u8(6) + u8(1) + u8(8) + "éé\0abc".encode()
    replies += u8(7) + u32(3) + u8(7) + u32(8)
    write(t, "replies-and-codes", u8(3) + replies)


def mpc_state(seq, flags, t, ref_i8):
    """A state of fuzz_targets/shm_mpc_step.rs: joint positions mapped into
    the limits (fractions `t` of u16::MAX), the reference in 1/400 m/s."""
    out = u8(1) + plant_state(seq, [0.0] * 3, [0.0] * 3, [0.0] * 3, flags)
    out += u8(1) + b"".join(u16(int(x * 65535)) for x in t)
    out += u8(0) + b"".join(struct.pack("<b", r) for r in ref_i8)
    return out


def mpc_seeds():
    t = "shm_mpc_step"
    # The default robot's q = (3.0, 0.4, -0.8) is a fraction
    # (0.5, 0.571, 0.357) of its joint ranges.
    mid = [0.5, 0.5714, 0.3571]
    s = mpc_state(1, START, mid, [40, 0, 0])
    s += mpc_state(2, 0, mid, [40, 0, 0])
    s += mpc_state(3, 0, mid, [40, 20, 0])
    write(t, "three-samples", s)
    s = u8(0) + config_request(20, 10, [2.0, 2.0, 0.5], 5.0, 20.0, 0.8)
    s += mpc_state(1, START, [0.1, 0.2, 0.9], [0, -40, 60])
    s += mpc_state(2, 0, [0.1, 0.2, 0.9], [0, -40, 60])
    s += u8(0) + config_request(20, 10, [2.0, 2.0, 0.5], 5.0, 20.0, 0.8)
    write(t, "configured-then-moving", s)
    s = u8(1) + plant_state(1, [float("nan"), 0.0, 0.0], [0.0] * 3, [0.0] * 3, START)
    s += u8(0) + u8(1)  # joint positions as given, reference as given
    s += mpc_state(2, END, mid, [0, 0, 0])
    write(t, "invalid-then-end", s)


# --- Postcard messages (fuzz_targets/movement_postcard.rs) -------------------


def varint(v):
    out = b""
    while True:
        byte = v & 0x7F
        v >>= 7
        if v:
            out += u8(byte | 0x80)
        else:
            return out + u8(byte)


def pc_f64(v):
    return struct.pack("<d", v)


def pc_string(s):
    b = s.encode()
    return varint(len(b)) + b


def movement_spec(id_, q, segments):
    out = varint(id_) + b"".join(pc_f64(x) for x in q) + varint(len(segments))
    for duration, velocity in segments:
        out += pc_f64(duration) + b"".join(pc_f64(x) for x in velocity)
    return out


def sample_record():
    f = lambda *xs: b"".join(pc_f64(x) for x in xs)  # noqa: E731
    return (
        f(0.0, 3.0, 0.4, -0.8, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 1.0, 2.0, 0.3)
        + f(0.6, 1.0) + varint(3)
        + f(0.05, 0.0, 0.0, 0.05, 0.0, 0.0)
        + varint(120000) + varint(100000) + varint(0) + varint(4) + varint(17)
        + f(0.0) + varint(250000) + u8(0) + u8(0)
    )


def postcard_seeds():
    t = "movement_postcard"
    spec = movement_spec(3, [3.0, 0.4, -0.8], [(1.0, [0.1, 0.0, 0.0]), (0.5, [0.0, 0.1, 0.2])])
    write(t, "request-two-segments", u8(0) + spec)
    write(t, "request-realtime-bad-start", u8(2) + movement_spec(4, [99.0, 0.0, 0.0], [(1.0, [0.0] * 3)]))
    write(t, "reply-refused", u8(1) + varint(1) + pc_string("movement 4: initial_q[0] = 99 is outside"))
    config = u8(1) + varint(25) + varint(13) + pc_f64(1.0) * 3 + pc_f64(5.0) + pc_f64(20.0) + pc_f64(0.5)
    log = (
        varint(3) + pc_f64(0.05) + varint(0) + config
        + varint(1) + sample_record()
        + pc_f64(3.0025) + pc_f64(0.4) + pc_f64(-0.8) + pc_f64(0.6) + pc_f64(0.6)
        + varint(1) + varint(0)  # Collision { first_sample: 0 }
        + varint(0) + varint(0) + varint(1)
    )
    write(t, "reply-played-one-sample", u8(1) + varint(0) + log)


if __name__ == "__main__":
    esdf_seeds()
    shm_seeds()
    mpc_seeds()
    postcard_seeds()
