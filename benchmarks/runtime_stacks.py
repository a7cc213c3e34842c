"""py-spy stacks to labels: which phase of the runtime each sampled stack is in (``summarise_profile``).

The rules name functions of the agent, the world server and the recorder; a renamed function shows up as
``other (...)`` in the profile until its rule follows it.
"""

from __future__ import annotations

import linecache
import re
import sys
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


_FRAME = re.compile(r"^(?P<func>.*) \((?P<file>[^():]*):(?P<line>\d+)\)$")


def _parse_frame(frame: str) -> tuple[str, str, int]:
    m = _FRAME.match(frame)
    if not m:
        return frame, "", 0
    return m["func"], m["file"], int(m["line"])


def _source(file: str, line: int) -> str:
    for base in (REPO, *map(Path, sys.path)):
        p = Path(base) / file
        if p.is_file():
            return linecache.getline(str(p), line).strip()
    return ""


def load_raw(path: Path) -> dict[str, Counter]:
    """py-spy raw (collapsed) output -> {thread label: Counter(stack tuple -> samples)}."""
    threads: dict[str, Counter] = defaultdict(Counter)
    for line in path.read_text(errors="replace").splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = stack.split(";")
        threads[frames[0]][tuple(frames[1:])] += int(count)
    return threads


def _classify(
    frames: tuple[str, ...],
    anchors: list[tuple[str, str, list[tuple[str, str]]]],
    put_label: str = "put (Zenoh call, GIL re-acquire included)",
) -> str | None:
    """Category of one stack, or None if none of the ``anchors`` is on it.

    ``anchors`` are ``(function suffix, category prefix, rules)``; the first of them (in list order) on the
    stack is used. ``rules`` map a function-name substring to a category; the first rule (in list order) that
    matches a frame under the anchor decides. A stack that ends in one of our own frames (a C/Rust call in
    progress) is named by that frame's source line: a ``.put(`` is Zenoh's put, a ``wait(`` a wait.
    A category that starts with ``idle`` or ``wait`` is not counted as busy.
    """
    parsed = [_parse_frame(f) for f in frames]
    names = [fn for fn, _, _ in parsed]
    found = next(  # the anchors in the order given: the most specific first
        ((k, a) for a in anchors for k, fn in enumerate(names) if fn.endswith(a[0])), None
    )
    if found is None:
        return None
    idx, (_, prefix, rules) = found
    below = names[idx + 1 :]
    for needle, cat in rules:  # in the order given: the most specific first
        if not needle or any(needle in fn for fn in below):
            return cat if cat.startswith(("idle", "wait")) else prefix + cat
    fn, file, line = parsed[-1]
    src = _source(file, line)
    if ".put(" in src:
        return prefix + put_label
    if "wait(" in src or ".recv()" in src:
        return "wait: " + prefix + f"{fn.rsplit('.', 1)[-1]} ({src.strip()[:40]})"
    return prefix + f"other ({fn.rsplit('.', 1)[-1]} {Path(file).name}:{line})"


def busy(cat: str) -> bool:
    return not cat.startswith(("idle", "wait"))


AGENT_RULES = [
    ("decode_detections", "decode detections (msgpack + checks)"),
    ("desired_input", "task: coverage (Voronoi cell, centroid)"),
    ("_PersistentQp.solve", "QP: OSQP update + ADMM solve"),
    ("certify_prepared", "QP: certified polish / hot start (exact KKT)"),
    ("solve_lp_prepared", "QP: relaxation LP (dual active set)"),
    ("solve_prepared", "QP: exact dual active-set fallback"),
    ("FovCbf.solve", "QP: rows, updates, Python glue"),
    ("encode_cmd", "encode cmd (msgpack)"),
    ("QpReport", "controller glue"),
    ("DroneController.step", "controller glue"),
]
WORLD_MAIN_RULES = [
    ("all_detections", "detections geometry (world_to_body, in_fov)"),
    ("encode_detections", "encode detections (msgpack)"),
    ("decode_cmd", "decode cmd (msgpack + checks)"),
    ("keys.parse", "cmd key parse"),
    ("sample_publish_time_ns", "cmd sample timestamp"),
    ("QueuedWriter.put", "queue samples for the recording"),
    ("QueuedWriter.kick", "queue samples for the recording"),
    ("CommandIntake.handle", "apply cmd (bookkeeping)"),
    ("CommandIntake.pending", "bookkeeping (pending, hover lists)"),
    ("encode_world_state", "encode world/state (msgpack)"),
    ("pose_rows", "world/state build (poses, edges)"),
    ("edges", "world/state build (poses, edges)"),
    ("WorldModel.step", "integrate (frames.integrate_body_velocity)"),
    ("_progress", "progress status line"),
    ("emit_status", "progress status line"),
    ("__enter__", "lock acquire"),
]
WORLD_LIVELINESS_RULES = [
    ("QueuedWriter.put", "queue liveliness sample"),
    ("_wake", "wake the main loop"),
]
WRITER_RULES = [
    ("RecordingWriter.write", "MCAP write (mcap writer, zstd)"),
    ("RecordingWriter.flush", "MCAP chunk flush"),
    ("Event.wait", "idle: writer waiting for samples"),
]
RECORDER_RULES = [
    ("sample_publish_time_ns", "sample timestamp"),
    ("QueuedWriter.put", "queue the sample"),
]


@dataclass
class ThreadProfile:
    label: str
    total: int
    cats: Counter


AGENT_ANCHORS = [
    # lockstep: the controller runs in the subscriber callback on Zenoh's own thread
    ("Agent.on_detections", "cb: ", AGENT_RULES),
    # realtime: a drone thread blocks in the RingChannel
    ("Agent.serve_ring", "ring: ", [("", "idle: waiting for detections (RingChannel.recv)")]),
]
WORLD_ANCHORS = [
    # The main thread: the intake's FifoChannel.recv is where it waits for the agents.
    ("CommandIntake.collect_lockstep", "main: ", WORLD_MAIN_RULES),
    ("WorldServer._run_ticks", "main: ", WORLD_MAIN_RULES),
    ("WorldServer._on_liveliness", "liveliness callback: ", WORLD_LIVELINESS_RULES),
    ("WorldServer._watchdog", "", [("", "idle: watchdog")]),
    ("QueuedWriter._write_loop", "recording writer: ", WRITER_RULES),
]
RECORDER_ANCHORS = [
    ("Recorder.on_sample", "cb: ", RECORDER_RULES),
    ("QueuedWriter._write_loop", "writer: ", WRITER_RULES),
]


def summarise_profile(raw: Path, role: str) -> list[ThreadProfile]:
    """Wall-clock samples per category for the threads of one process."""
    anchors = {"agent": AGENT_ANCHORS, "world": WORLD_ANCHORS, "recorder": RECORDER_ANCHORS}[role]
    threads = load_raw(raw)
    out = []
    for label, stacks in threads.items():
        total = sum(stacks.values())
        cats: Counter = Counter()
        for frames, cnt in stacks.items():
            cat = _classify(frames, anchors)
            if cat is None:
                fn = _parse_frame(frames[-1])[0] if frames else ""
                cat = "idle (no Python frame of ours: waiting in Zenoh/threading)"
                if fn.endswith(("Condition.wait", "Event.wait")):
                    cat = "idle (waiting for the end of the run)"
            cats[cat] += cnt
        out.append(ThreadProfile(label, total, cats))
    return out
