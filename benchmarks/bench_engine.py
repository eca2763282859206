"""Speed and memory of the engine, side by side with another git revision's engine.

Run: ``.venv/bin/python benchmarks/bench_engine.py [--against REV] [--seeds N] [--quick]
[--mating encounter] [--pairs N]``

Both engines run in their own long-lived worker process (this working tree's package, and the
package of ``REV`` extracted with ``git archive`` into a directory of the system's temporary
directory, kept there so that its numba cache survives), and every measurement alternates
between the two, so that the load of a shared machine hits both alike. Each worker first makes
a short run of every task and recombination under the benchmark's mating (and one deferred),
unmeasured, so that no measured run pays for loading compiled code. Measured:

1. CPU seconds per 80,000-cycle run of a trivial and a Cross cell of each task (Memory Genome,
   p = 5, 26 robots), with the kernel's robot-steps per CPU second and the genome work's share
   of the run: everything beyond the cycles' own work (sensing, stepping, moving, fitness), so
   mutation, reproduction, the Memory Genome and the calls between them. An engine whose kernel
   makes the genome events itself runs each run a second time with the events left to the
   caller (``_Run(defer=True)``, the same run), and the kernel's time in that run is the
   cycles' own work; in an engine without, it is the kernel's time in the run itself.
2. The paper's study (docs/spec.md §9) projected from one run of each of the eight sets at p = 1, 5
   and 10, weighted like its p = 1..10 mix: CPU seconds per run on average.
3. A worker's cold start: a fresh interpreter that imports the engine and runs a tiny
   simulation with numba's cache warm, as the CPU seconds of the whole process, started as a
   Dask nanny starts its worker (numpy's thread pools of one thread, bytecode compiled), beside
   numba's own floor: the same interpreter importing numpy and numba (its numpy and cffi
   support loaded without scipy.linalg and cffi, as the engine loads them) and calling one cached
   compiled function of one line (numba builds its compiler's context on a process's first
   compiled call, cached or not), which no engine built on numba's cache starts under; and
   how a worker of ``marbctl run``'s local executor starts: forked from the fork server that
   imported the engine and loaded its kernel once (marbctl.worker_preload), as wall seconds
   from a new pool to its first result, and the server's own start.
4. Peak resident memory of a worker process that runs the paper cell.

``--mating encounter`` takes 1, 2 and 4 under mating by encounter (the default range): the same
runs in both engines where the revision has the setting, so the ratio is the engine's speed alone.

``--pairs N`` measures instead only the four cells, in N fresh pairs of workers, and prints the
median of the pairs' ratios: the resolution a change of a few per cent needs (see paired).

CPU time, not wall time, is the figure to compare when the machine is shared: other processes
inflate the wall time of everything.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from statistics import mean, median
from typing import Any

REPOSITORY = Path(__file__).resolve().parents[1]
CYCLES = 80_000
PAPER: dict[str, Any] = {"memory_genome": True, "parents": 5, "robots": 26}
CELLS: dict[str, dict[str, Any]] = {
    "collision avoidance, trivial": {"task": "collision_avoidance", "recombination": "trivial"},
    "collision avoidance, Cross": {"task": "collision_avoidance", "recombination": "cross"},
    "gate passing, trivial": {"task": "gate_passing", "recombination": "trivial"},
    "gate passing, Cross": {"task": "gate_passing", "recombination": "cross"},
}

# One run per request line {"settings": {...}, "seed": n}; one JSON answer line per run. Only
# run_simulation, Settings and the kernel are used: kernel.compiled_run_cycles where the
# revision calls the kernel's compiled code through it, else kernel.run_cycles, which every
# revision has.
_WORKER = """
import inspect, json, os, sys, time
from marbctl.engine import evolution, kernel
from marbctl.engine.evolution import run_simulation
from marbctl.engine.settings import Settings

defer = "defer" in inspect.signature(evolution._Run).parameters

inside = [0.0]

def timer(run_cycles):
    def timed(*args):
        start = time.process_time()
        reached = run_cycles(*args)
        inside[0] += time.process_time() - start
        return reached
    return timed

if hasattr(kernel, "compiled_run_cycles"):
    compiled_run_cycles = kernel.compiled_run_cycles
    kernel.compiled_run_cycles = lambda *args: timer(compiled_run_cycles(*args))
else:
    kernel.run_cycles = timer(kernel.run_cycles)
# Every compiled function the measured runs call is loaded (or compiled) before the first one:
# a short run of each task and recombination under the benchmark's mating (given as JSON in
# BENCH_MATING), and deferred where the engine can defer.
mating = json.loads(os.environ["BENCH_MATING"])
for task in ("collision_avoidance", "gate_passing"):
    for recombination in ("trivial", "cross"):
        warm = Settings(task=task, recombination=recombination, cycles=2000, **mating)
        run_simulation(warm, 0)
        if defer:
            evolution._Run(warm, 0, None, defer=True).run()
print("ready", flush=True)
import os, marbctl
print(os.path.dirname(marbctl.__file__), flush=True)
for line in sys.stdin:
    request = json.loads(line)
    settings = Settings.model_validate(request["settings"])
    inside[0] = 0.0
    start = time.process_time()
    run_simulation(settings, request["seed"])
    cpu = time.process_time() - start
    if defer:
        inside[0] = 0.0
        evolution._Run(settings, request["seed"], None, defer=True).run()
    steps = settings.robots * settings.cycles
    print(json.dumps({"cpu": cpu, "kernel": inside[0], "steps": steps}), flush=True)
"""

_START = (
    "from marbctl.engine.evolution import run_simulation\n"
    "from marbctl.engine.settings import Settings\n"
    "run_simulation(Settings(robots=4, cycles=100), 0)\n"
)

# The local executor's pool (marbctl.runner); the first pool also starts the fork server, a
# second one forks its worker from that server. Wall seconds, printed as JSON.
_FORKED = (
    "import functools, json, time\n"
    "from marbctl.engine.evolution import run_simulation\n"
    "from marbctl.engine.settings import Settings\n"
    "from marbctl.runner import _local_pool\n"
    "tiny = functools.partial(run_simulation, Settings(robots=4, cycles=100), 0)\n"
    "times = []\n"
    "for _ in range(3):\n"
    "    start = time.perf_counter()\n"
    "    pool = _local_pool(1)\n"
    "    pool.executor.submit(tiny).result()\n"
    "    times.append(time.perf_counter() - start)\n"
    "    pool.executor.shutdown()\n"
    "print(json.dumps(times))\n"
)

# numba's floor: one cached compiled function of one line, in a module of the directory given,
# numba's numpy and cffi support loaded with scipy.linalg and cffi hidden, as the engine loads
# them (world.sensors).
_FLOOR_MODULE = (
    "import sys, numba\n"
    "sys.modules['scipy.linalg'] = sys.modules['cffi'] = None\n"
    "import numba.np.arraymath, numba.core.typing.cffi_utils\n"
    "del sys.modules['scipy.linalg'], sys.modules['cffi']\n"
    "@numba.njit(cache=True)\n"
    "def one(x):\n"
    "    return x + 1\n"
)
_FLOOR = "import sys; sys.path.insert(0, {directory!r}); import floor; floor.one(1)\n"

_RSS = (
    "import resource\n"
    "from marbctl.engine.evolution import run_simulation\n"
    "from marbctl.engine.settings import Settings\n"
    "run_simulation(Settings.model_validate({cell}), 1)\n"
    "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
)


def revision_package(revision: str) -> Path:
    """A directory holding the ``marbctl`` package of a git revision, extracted once."""
    sha = subprocess.run(
        ["git", "-C", str(REPOSITORY), "rev-parse", "--verify", f"{revision}^{{commit}}"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    target = Path(tempfile.gettempdir()) / f"marbctl-bench-{sha[:12]}"
    if not (target / "marbctl" / "__init__.py").exists():
        archive = subprocess.run(
            ["git", "-C", str(REPOSITORY), "archive", "--format=tar", sha, "marbctl"],
            check=True,
            capture_output=True,
        ).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(target, filter="data")
    return target


class Engine:
    """One revision's engine in a worker process of its own."""

    def __init__(self, name: str, root: Path, mating: dict[str, str]) -> None:
        self.name = name
        # ``python -c`` puts its working directory first on the path: it must be the root too.
        self.root = root
        self.env = {**os.environ, "PYTHONPATH": str(root)}
        self.process = subprocess.Popen(
            [sys.executable, "-c", _WORKER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env={**self.env, "BENCH_MATING": json.dumps(mating)},
            cwd=root,
        )
        assert self.process.stdout is not None
        if self.process.stdout.readline().strip() != "ready":
            raise RuntimeError(f"the {name} engine's worker did not start")
        package = Path(self.process.stdout.readline().strip())
        if package != (root / "marbctl").resolve():
            raise RuntimeError(f"the {name} engine's worker imported {package}, not {root}")

    def run(self, settings: dict[str, Any], seed: int) -> dict[str, float]:
        """CPU seconds of the run, of its kernel, and its robot-steps."""
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write(json.dumps({"settings": settings, "seed": seed}) + "\n")
        self.process.stdin.flush()
        answer: dict[str, float] = json.loads(self.process.stdout.readline())
        return answer

    def child_cpu(self, script: str, env: dict[str, str] | None = None) -> tuple[float, str]:
        """CPU seconds of a fresh interpreter running ``script`` with this engine (in ``env``,
        default this engine's), its output."""
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = subprocess.run(
            [sys.executable, "-c", script],
            check=True,
            capture_output=True,
            text=True,
            env=self.env if env is None else env,
            cwd=self.root,
        ).stdout
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
        return cpu, out

    def close(self) -> None:
        assert self.process.stdin is not None
        self.process.stdin.close()
        self.process.wait()


def alternating(engines: list[Engine], round_: int) -> list[Engine]:
    """The engines in this round's order: each goes first every other round."""
    return engines if round_ % 2 == 0 else engines[::-1]


def cells(engines: list[Engine], cycles: int, seeds: int, mating: dict[str, str]) -> None:
    print(f"\nCPU seconds per run ({cycles:,} cycles; mean of seeds 1..{seeds}):")
    header = f"  {'cell':<30}" + "".join(f"{e.name:>12}" for e in engines)
    print(header + f"{'ratio':>8}   kernel M robot-steps/s, genome share")
    for name, cell in CELLS.items():
        settings = {**PAPER, **cell, **mating, "cycles": cycles}
        results: dict[str, list[dict[str, float]]] = {e.name: [] for e in engines}
        for seed in range(1, seeds + 1):
            for e in alternating(engines, seed):
                results[e.name].append(e.run(settings, seed))
        cpu = {k: mean(r["cpu"] for r in v) for k, v in results.items()}
        line = f"  {name:<30}" + "".join(f"{cpu[e.name]:>12.2f}" for e in engines)
        if len(engines) == 2:
            line += f"{cpu[engines[1].name] / cpu[engines[0].name]:>7.2f}x"
        for e in engines:
            runs = results[e.name]
            kernel = sum(r["kernel"] for r in runs)
            steps = sum(r["steps"] for r in runs)
            share = 1.0 - kernel / sum(r["cpu"] for r in runs)
            line += f"   {e.name}: {steps / kernel / 1e6:.2f} M/s, {100 * share:.0f} %"
        print(line)


def paired(against: str, pairs: int, cycles: int, mating: dict[str, str]) -> None:
    """Each cell's ratio of ``against``'s CPU time to this tree's, over fresh pairs of workers.

    A process's speed differs from the next one's by a few per cent on a shared machine (its
    memory layout, its hash seed), which a single pair of workers cannot tell from a change of
    2 %. Every pair here is started anew and runs the four cells once (seed 1), the two engines
    alternating which goes first; the median of the pairs' ratios, with their range, is the
    figure. An engine against itself gave medians of 1.00 (ranges 0.99-1.04) in a quiet hour of
    this 2-core machine and 1.01-1.03 (ranges 0.94-1.14) in a busy one: repeat a comparison
    before trusting a difference of 2 %.
    """
    base = revision_package(against)
    ratios: dict[str, list[tuple[float, float, float]]] = {name: [] for name in CELLS}
    totals: list[float] = []
    for k in range(pairs):
        engines = [Engine("this", REPOSITORY, mating), Engine(against[:10], base, mating)]
        spent = [0.0, 0.0]
        try:
            for c, (name, cell) in enumerate(CELLS.items()):
                settings = {**PAPER, **cell, **mating, "cycles": cycles}
                runs = {e.name: e.run(settings, 1) for e in alternating(engines, k + c)}
                this, other = runs["this"], runs[engines[1].name]
                ratios[name].append(
                    (
                        other["cpu"] / this["cpu"],
                        other["kernel"] / this["kernel"],
                        (other["cpu"] - other["kernel"]) / (this["cpu"] - this["kernel"]),
                    )
                )
                spent[0] += this["cpu"]
                spent[1] += other["cpu"]
        finally:
            for e in engines:
                e.close()
        totals.append(spent[1] / spent[0])
    print(
        f"\n{against} against this tree in {pairs} fresh pairs of workers ({cycles:,} cycles, "
        "seed 1): the median of the pairs' ratios of CPU time, above 1 where this is faster"
    )
    print(f"  {'cell':<30}{'run':>8} {'(range)':<14}{'kernel':>8}{'genome':>8}")
    for name, values in ratios.items():
        run, kernel, genome = (sorted(column) for column in zip(*values, strict=True))
        print(
            f"  {name:<30}{median(run):>8.3f} ({run[0]:.3f}-{run[-1]:.3f}) "
            f"{median(kernel):>7.3f}{median(genome):>8.3f}"
        )
    print(f"  {'the four cells':<30}{median(totals):>8.3f} ({min(totals):.3f}-{max(totals):.3f})")


def study(engines: list[Engine], cycles: int, mating: dict[str, str]) -> None:
    # One run per set at p = 1, 5, 10; p = 2..10 take about the time of p = 5 and p = 10
    # (reproduction costs the same for every p > 1 but the group size), so weight p = 1 once,
    # p = 5 five times (2..6) and p = 10 four times (7..10).
    weights = {1: 1, 5: 5, 10: 4}
    total = {e.name: 0.0 for e in engines}
    genome = {e.name: 0.0 for e in engines}
    round_ = 0
    for memory in (False, True):
        for task in ("collision_avoidance", "gate_passing"):
            for recombination in ("trivial", "cross"):
                for p, w in weights.items():
                    settings = {
                        "memory_genome": memory,
                        "task": task,
                        "recombination": recombination,
                        "parents": p,
                        "cycles": cycles,
                        **mating,
                    }
                    for e in alternating(engines, round_):
                        r = e.run(settings, 7)
                        total[e.name] += w * r["cpu"]
                        genome[e.name] += w * (r["cpu"] - r["kernel"])
                    round_ += 1
    runs = 8 * sum(weights.values())
    scale = CYCLES / cycles
    print(
        f"\nthe paper's study, projected from {runs // sum(weights.values()) * 3} runs of "
        f"{cycles:,} cycles (shorter runs than 80,000 underestimate it: genomes grow):"
    )
    for e in engines:
        per_run = total[e.name] / runs * scale
        share = genome[e.name] / total[e.name]
        print(
            f"  {e.name:>10}: {per_run:.2f} CPU-s per 80,000-cycle run on average, genome work "
            f"{100 * share:.0f} %; 2080 runs on 2 idle cores: {2080 * per_run / 2 / 60:.0f} min"
        )
    if len(engines) == 2:
        print(f"  ratio: {total[engines[1].name] / total[engines[0].name]:.2f}x")


def worker_env(e: Engine) -> dict[str, str]:
    """The environment of a Dask worker process for engine ``e``, as its nanny starts it: the
    nanny's ``distributed.nanny.pre-spawn-environ`` (its default) gives numpy's thread pools
    one thread, whose start is otherwise a tenth of a CPU second; and an installed package has
    its bytecode compiled (this benchmark compiles both trees' first), whatever this shell's
    PYTHONDONTWRITEBYTECODE says."""
    env = {k: v for k, v in e.env.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    return env


def cold_start(engines: list[Engine]) -> None:
    for e in engines:
        subprocess.run(
            [sys.executable, "-m", "compileall", "-q", str(e.root / "marbctl")],
            check=True,
            env=worker_env(e),
        )
    cpu: dict[str, list[float]] = {e.name: [] for e in engines}
    with tempfile.TemporaryDirectory() as directory:
        (Path(directory) / "floor.py").write_text(_FLOOR_MODULE)
        floor = _FLOOR.format(directory=directory)
        engines[0].child_cpu(floor, worker_env(engines[0]))  # its cache written
        for round_ in range(4):
            for e in alternating(engines, round_):
                cpu[e.name].append(e.child_cpu(_START, worker_env(e))[0])
            cpu.setdefault("floor", []).append(
                engines[0].child_cpu(floor, worker_env(engines[0]))[0]
            )
    print(
        "\ncold worker start (fresh interpreter to a first result, numba cache warm, in a Dask "
        "worker's environment), CPU-s:"
    )
    for name, spent in cpu.items():
        label = "numba's floor (numpy, numba, one cached function)" if name == "floor" else name
        print(f"  {label:>10}: best {min(spent):.2f}, median of 4 {sorted(spent)[1]:.2f}")
    print("\na local executor's worker, forked from the fork server, to a first result, wall s:")
    for e in engines:
        try:
            server, *forked = json.loads(e.child_cpu(_FORKED)[1])
        except subprocess.CalledProcessError:
            print(f"  {e.name:>10}: no local pool of this form in this revision")
            continue
        print(
            f"  {e.name:>10}: a forked worker {max(forked):.2f} (worst of {len(forked)}); "
            f"the server's start with the first worker {server:.2f}"
        )


def peak_rss(engines: list[Engine], cycles: int, mating: dict[str, str]) -> None:
    cell = {**PAPER, **CELLS["gate passing, Cross"], **mating, "cycles": cycles}
    script = _RSS.format(cell=repr(cell))
    print("\npeak RSS of a worker running the gate passing Cross cell:")
    for e in engines:
        rss = int(e.child_cpu(script)[1].strip()) / 1024
        print(f"  {e.name:>10}: {rss:.1f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--against", default="main", help="git revision to compare with (default: main)"
    )
    parser.add_argument("--seeds", type=int, default=2, help="seeds per cell (default: 2)")
    parser.add_argument("--quick", action="store_true", help="shorter runs (20,000 cycles)")
    parser.add_argument("--alone", action="store_true", help="this working tree only")
    parser.add_argument(
        "--mating",
        choices=("clock", "encounter"),
        default="clock",
        help="the runs' mating (default: clock, the paper's)",
    )
    parser.add_argument(
        "--pairs",
        type=int,
        default=0,
        help="only compare the four cells with --against over this many fresh pairs of workers",
    )
    args = parser.parse_args()
    cycles = 20_000 if args.quick else CYCLES
    # Under the clock the setting is left out, so that revisions without it run too.
    mating = {} if args.mating == "clock" else {"mating": args.mating}
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    if args.pairs:
        paired(args.against, args.pairs, cycles, mating)
        print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
        return
    engines = [Engine("this", REPOSITORY, mating)]
    if not args.alone:
        engines.append(Engine(args.against[:10], revision_package(args.against), mating))
    try:
        cells(engines, cycles, args.seeds, mating)
        study(engines, cycles, mating)
        cold_start(engines)
        peak_rss(engines, cycles, mating)
    finally:
        for e in engines:
            e.close()
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
