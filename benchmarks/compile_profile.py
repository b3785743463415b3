"""Where the test suite's time goes: a pytest plugin that records, per test, JAX's backend compile,
trace and lowering seconds and the persistent cache's hits and misses (from `jax.monitoring`),
and, run as a script, the table of them by file and the heaviest tests.

    PYTHONPATH=.:benchmarks MJX_QUAD_PROFILE_DIR=/tmp/prof python -m pytest -q -p compile_profile tests
    python benchmarks/compile_profile.py /tmp/prof

Each pytest process (each xdist worker) writes its own JSON file into $MJX_QUAD_PROFILE_DIR.
Subprocesses that tests start (the CLI, checkpoint kills) are not recorded.
"""

import collections
import glob
import json
import os
import sys

COLUMNS = ("n_compiles", "backend_compile_duration", "jaxpr_trace_duration",
           "jaxpr_to_mlir_module_duration", "cache_hits", "cache_misses")

_current = {"test": "collection"}
_records: dict[str, dict[str, float]] = {}


def _add(key: str, value: float) -> None:
    row = _records.setdefault(_current["test"], {})
    row[key] = row.get(key, 0.0) + value


def _on_duration(event: str, duration: float, **_) -> None:
    name = event.rsplit("/", 1)[-1]
    _add(name, duration)
    if name == "backend_compile_duration":
        _add("n_compiles", 1)


def _on_event(event: str, **_) -> None:
    _add(event.rsplit("/", 1)[-1], 1)


def pytest_configure(config):
    import jax.monitoring
    jax.monitoring.register_event_duration_secs_listener(_on_duration)
    jax.monitoring.register_event_listener(_on_event)


def pytest_runtest_setup(item):
    _current["test"] = item.nodeid


def pytest_unconfigure(config):
    out = os.environ.get("MJX_QUAD_PROFILE_DIR", "compile-profile")
    os.makedirs(out, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(os.path.join(out, f"{worker}-{os.getpid()}.json"), "w") as f:
        json.dump(_records, f)


def report(directory: str, top: int = 30) -> None:
    tests: dict[str, dict[str, float]] = {}
    for path in glob.glob(os.path.join(directory, "*.json")):
        with open(path) as f:
            tests.update(json.load(f))
    if not tests:
        sys.exit(f"no profile files in {directory}")
    files = collections.defaultdict(collections.Counter)
    for test, row in tests.items():
        files[test.split("::")[0]].update(row)
    print("| file | " + " | ".join(COLUMNS) + " |\n|---|" + "---|" * len(COLUMNS))
    total = collections.Counter()
    for name, row in sorted(files.items(), key=lambda kv: -kv[1]["backend_compile_duration"]):
        total.update(row)
        print(f"| {name} | " + " | ".join(f"{row.get(k, 0):.1f}" for k in COLUMNS) + " |")
    print("| total | " + " | ".join(f"{total.get(k, 0):.1f}" for k in COLUMNS) + " |\n")
    print("| backend compile (s) | compiles | trace (s) | test |\n|---|---|---|---|")
    heavy = sorted(tests.items(), key=lambda kv: -kv[1].get("backend_compile_duration", 0))
    for test, row in heavy[:top]:
        print(f"| {row.get('backend_compile_duration', 0):.1f} | {row.get('n_compiles', 0):.0f} "
              f"| {row.get('jaxpr_trace_duration', 0):.1f} | {test} |")


if __name__ == "__main__":
    report(sys.argv[1] if len(sys.argv) > 1 else "compile-profile")
