"""/proc sampling for the runtime benchmark: CPU (per process and per thread group) and memory of a
process's children, and of the whole machine. Linux only; no Zenoh, no swarm imports."""

from __future__ import annotations

import contextlib
import os
import re
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

CLK_TCK = os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError), open(f"/proc/{pid}/task/{task}/children") as fh:
                out.update(int(x) for x in fh.read().split())
        return out
    except OSError:
        pass
    # No /proc/<pid>/task/<tid>/children: scan every process's PPID.
    for name in os.listdir("/proc"):
        if name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError), open(f"/proc/{name}/stat") as fh:
                if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                    out.add(int(name))
    return out


def _cpu_ticks(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            rest = fh.read().rsplit(")", 1)[1].split()
        return int(rest[11]) + int(rest[12])  # utime + stime (fields 14, 15)
    except (OSError, IndexError, ValueError):
        return None


def _mem_kib(pid: int) -> dict[str, int]:
    out = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    out[line.split(":")[0]] = int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return out


def _system_cpu() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine."""
    with open("/proc/stat") as fh:
        vals = [int(v) for v in fh.readline().split()[1:]]
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
    return sum(vals) - idle, sum(vals)


def _role(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            argv = fh.read().decode(errors="replace").split("\0")
    except OSError:
        return "?"
    joined = " ".join(argv)
    if "drone_agent" in joined or " agent " in f" {joined} ":
        with contextlib.suppress(ValueError, IndexError):
            return f"agent-{argv[argv.index('--id') + 1]}"
        return "agent"
    if "world_server" in joined or " world " in f" {joined} ":
        return "world"
    if "recorder" in joined or " record " in f" {joined} ":
        return "recorder"
    return argv[0] if argv else "?"


KNOWN_ROLES = ("agent", "world", "recorder")


@dataclass
class ProcTrack:
    role: str
    cpu: list[tuple[float, int]] = field(default_factory=list)  # (time.time(), jiffies)
    rss_kib: int = 0
    hwm_kib: int = 0
    threads: dict[str, list[tuple[float, int]]] = field(default_factory=dict)  # thread group -> cpu series


def _thread_cpu(pid: int) -> dict[str, int]:
    """CPU jiffies per thread group (the thread name without its trailing number) of one process."""
    out: Counter = Counter()
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return {}
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                text = fh.read()
        except OSError:
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        rest = text.rsplit(")", 1)[1].split()
        group = "main (Python)" if tid == str(pid) else re.sub(r"[-_:]?\d+$", "", name) or name
        if group.startswith("python"):
            group = "pyo3 callback threads"
        out[group] += int(rest[11]) + int(rest[12])
    return dict(out)


class ProcSampler(threading.Thread):
    """Samples CPU (every ``interval`` s) and memory (every ``mem_every`` samples) of a process's children."""

    def __init__(
        self,
        root_pid: int | None = None,
        pids: dict[int, str] | None = None,
        interval: float = 0.1,
        mem_every: int = 5,
        per_thread: bool = False,
    ) -> None:
        super().__init__(daemon=True)
        self.per_thread = per_thread
        self.root_pid = root_pid
        self.interval = interval
        self.mem_every = mem_every
        self.tracks: dict[int, ProcTrack] = {p: ProcTrack(r) for p, r in (pids or {}).items()}
        self.system: list[tuple[float, int, int]] = []
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)

    def run(self) -> None:
        k = 0
        while not self._halt.is_set():
            now = time.time()
            if self.root_pid is not None and k % 5 == 0:
                for pid in _children(self.root_pid):
                    if pid not in self.tracks:
                        self.tracks[pid] = ProcTrack(_role(pid))
            with contextlib.suppress(OSError, ValueError, IndexError):
                self.system.append((now, *_system_cpu()))
            for pid, tr in self.tracks.items():
                if not tr.role.startswith(KNOWN_ROLES):  # read before its exec, or not ours
                    tr.role = _role(pid)
                c = _cpu_ticks(pid)
                if c is None:
                    continue
                tr.cpu.append((now, c))
                if self.per_thread:
                    for group, jiffies in _thread_cpu(pid).items():
                        tr.threads.setdefault(group, []).append((now, jiffies))
                if k % self.mem_every == 0:
                    mem = _mem_kib(pid)
                    tr.rss_kib = mem.get("VmRSS", tr.rss_kib)
                    tr.hwm_kib = max(tr.hwm_kib, mem.get("VmHWM", 0), tr.rss_kib)
            k += 1
            self._halt.wait(self.interval)


def _interp(series: list[tuple[float, int]], t: float, slack: float = 0.5) -> float | None:
    """The series at time ``t``, linear between samples; held at its ends for up to ``slack`` s (a process
    that exits right after the last tick is sampled a little before it), else None."""
    if not series or t < series[0][0] - slack or t > series[-1][0] + slack:
        return None
    if t <= series[0][0]:
        return float(series[0][1])
    if t >= series[-1][0]:
        return float(series[-1][1])
    for (t0, v0), (t1, v1) in zip(series, series[1:], strict=False):
        if t0 <= t <= t1:
            return v0 + (v1 - v0) * ((t - t0) / (t1 - t0) if t1 > t0 else 0.0)
    return float(series[-1][1])


def cpu_seconds(series: list[tuple[float, int]], t0: float, t1: float) -> float | None:
    """CPU seconds a process used in [t0, t1] (wall, s), from its samples; None if not covered."""
    a, b = _interp(series, t0), _interp(series, t1)
    if a is None or b is None:
        return None
    return (b - a) / CLK_TCK


def system_busy(samples: list[tuple[float, int, int]], t0: float, t1: float) -> float | None:
    """Busy fraction of all cores in [t0, t1], from /proc/stat samples."""
    busy = _interp([(t, b) for t, b, _ in samples], t0), _interp([(t, b) for t, b, _ in samples], t1)
    total = _interp([(t, s) for t, _, s in samples], t0), _interp([(t, s) for t, _, s in samples], t1)
    if None in busy or None in total or total[1] == total[0]:
        return None
    return (busy[1] - busy[0]) / (total[1] - total[0])
