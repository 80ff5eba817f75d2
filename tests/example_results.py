"""Run every example scene and record or compare the numbers of its JSON result.

``python tests/example_results.py record FILE`` runs ``springfem run SCENE --json`` for every
``examples/*.toml`` and writes the numbers of each result to FILE; ``... check FILE`` runs
them again and reports every number that moved by more than ``--rtol`` (relative, default
1e-8) plus ``--atol`` (default 1e-10). Timings, paths and host descriptions are skipped.
The exit status is 1 when a number moved or a key appeared or vanished.
"""

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = ("scene", "time", "seconds", "elapsed", "path", "file", "host", "load", "rss", "memory",
        "wall")


def flatten(obj, prefix=""):
    """Numbers and strings of a JSON object, keyed by their dotted path."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if any(s in k.lower() for s in SKIP):
                continue
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    if isinstance(obj, list):
        out = {}
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}{i}."))
        return out
    return {prefix.rstrip("."): obj}


def run_all(out_dir):
    results = {}
    for scene in sorted((ROOT / "examples").glob("*.toml")):
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "springfem", "run", str(scene), "--json",
                               "--quiet", "--out", str(out_dir / scene.stem)],
                              capture_output=True, text=True, cwd=ROOT)
        if proc.returncode != 0:
            raise SystemExit(f"{scene.name}: exit {proc.returncode}\n{proc.stderr}")
        results[scene.name] = flatten(json.loads(proc.stdout))
        print(f"{scene.name}: {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return results


def differences(old, new, rtol, atol):
    lines = []
    for name in sorted(set(old) | set(new)):
        a, b = old.get(name), new.get(name)
        if a is None or b is None:
            lines.append(f"{name}: only in {'old' if b is None else 'new'}")
            continue
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                lines.append(f"{name} {key}: only in {'old' if key not in b else 'new'}")
                continue
            x, y = a[key], b[key]
            if isinstance(x, (int, float)) and isinstance(y, (int, float)) \
                    and not isinstance(x, bool):
                same = (math.isnan(x) and math.isnan(y)) if (isinstance(x, float)
                                                             and math.isnan(x)) else \
                    abs(x - y) <= atol + rtol * abs(x)
            else:
                same = x == y
            if not same:
                lines.append(f"{name} {key}: {x!r} -> {y!r}")
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=["record", "check"])
    parser.add_argument("file", type=Path)
    parser.add_argument("--out", type=Path, default=Path("/tmp/springfem-examples"))
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--atol", type=float, default=1e-10)
    args = parser.parse_args()
    results = run_all(args.out)
    if args.mode == "record":
        args.file.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
        return 0
    lines = differences(json.loads(args.file.read_text()), results, args.rtol, args.atol)
    print("\n".join(lines) if lines else f"{len(results)} scenes: every number unchanged")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
