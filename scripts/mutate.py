#!/usr/bin/env python3
"""Mutation harness for bounce's kernels (docs/MUTATION.md).

Each mutant in tests/mutation/mutants.txt is a small edit of one kernel source file. The harness
applies it to a copy of kernels/, points the built tests at that copy through BOUNCE_KERNEL_DIR, gives
PoCL a cache directory of the mutant's own, and runs the test programs of the mutant's kernel
families. A mutant is killed when at least one of those cases fails; the table names the cases
that killed it. The run fails (exit 1) when a mutant not marked equivalent survives, or, with
--min-kills K, when one is killed by fewer than K cases.

The unmutated kernels are run first, the same way, and every selected case must pass: a harness over
failing tests would count their failures as kills.

PoCL keys its kernel cache by the program's source, options and device, so each mutant's cache starts
as a copy of the baseline run's cache: the unmutated programs are not rebuilt, and no mutated program
can be served from another's binary.
"""

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MUTANTS = ROOT / "tests" / "mutation" / "mutants.txt"


@dataclass
class Mutant:
    id: str
    file: str
    families: list
    reason: str
    old: str
    new: str
    equivalent: str = ""
    requires: list = field(default_factory=list)
    skipped: list = field(default_factory=list)  # the required flags this CPU lacks
    line: int = 0
    killed_by: list = field(default_factory=list)
    seconds: float = 0.0


class MutantFileError(Exception):
    pass


def parse_mutants(path):
    """Blocks separated by blank lines; keys 'id:', 'file:', 'families:', 'reason:', optional
    'equivalent:' and 'requires:' (CPU flags, as /proc/cpuinfo names them, that the mutated code path
    is compiled for: elsewhere the mutant is skipped); the edit as one or more '- ' lines (the original text, which must occur exactly once
    in the file) and '+ ' lines (its replacement; none deletes it)."""
    mutants, block, start = [], [], 0
    lines = path.read_text().splitlines() + [""]
    for number, raw in enumerate(lines, 1):
        if raw.startswith("#"):
            continue
        if raw.strip() == "":
            if block:
                mutants.append(parse_block(path, start, block))
                block = []
            continue
        if not block:
            start = number
        block.append(raw)
    ids = [m.id for m in mutants]
    for i in ids:
        if ids.count(i) > 1:
            raise MutantFileError(f"{path}: mutant id '{i}' appears {ids.count(i)} times")
    return mutants


def parse_block(path, start, block):
    keys, old, new = {}, [], []
    for offset, raw in enumerate(block):
        where = f"{path}:{start + offset}"
        if raw.startswith("- ") or raw == "-":
            old.append(raw[2:])
        elif raw.startswith("+ ") or raw == "+":
            new.append(raw[2:])
        else:
            key, sep, value = raw.partition(":")
            if not sep or key not in ("id", "file", "families", "reason", "equivalent", "requires"):
                raise MutantFileError(f"{where}: expected 'key: value' (id, file, families, reason, "
                                      f"equivalent, requires) or a '- '/'+ ' edit line, got: {raw!r}")
            keys[key] = value.strip()
    for key in ("id", "file", "families", "reason"):
        if not keys.get(key):
            raise MutantFileError(f"{path}:{start}: mutant lacks '{key}:'")
    if not old:
        raise MutantFileError(f"{path}:{start}: mutant {keys['id']} has no '- ' line to replace")
    return Mutant(keys["id"], keys["file"], keys["families"].split(), keys["reason"], "\n".join(old),
                  "\n".join(new), keys.get("equivalent", ""), keys.get("requires", "").split())


def cpu_flags():
    """The CPU's feature flags (the 'flags' line of /proc/cpuinfo); empty where it cannot be read."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def missing_flags(mutant, flags):
    """The flags the mutant requires that this CPU lacks: its code path is not compiled here."""
    return [f for f in mutant.requires if f not in flags]


def locate(mutant, kernels):
    """The mutant's line in its file; raises unless its original text occurs exactly once."""
    path = kernels / mutant.file
    if not path.is_file():
        raise MutantFileError(f"mutant {mutant.id}: no file kernels/{mutant.file}")
    text = path.read_text()
    count = text.count(mutant.old)
    if count != 1:
        raise MutantFileError(f"mutant {mutant.id}: its text occurs {count} times in kernels/{mutant.file} "
                              f"(expected exactly once; the kernel changed, update the mutant):\n{mutant.old}")
    mutant.line = text[: text.index(mutant.old)].count("\n") + 1
    return text


# The test programs that exercise each kernel family. Catch2 programs run whole, one process each
# (the kernels are built once a program, not once a case), and report every case in JUnit XML.
FAMILIES = {
    "reflect": ["test_reflect", "test_reflect_paths", "test_cli", "test_bench"],
    "storage": ["test_reflect", "test_reflect_paths", "test_bench"],
    "intersect": ["test_intersect", "test_bvh", "test_render"],
    "render": ["test_render", "test_cli"],
}


def run_cases(build, families, kernel_dir, cache_dir, jobs, timeout, report_dir):
    """Runs the test programs of the families; returns (failed case names, cases run)."""
    env = dict(os.environ, BOUNCE_KERNEL_DIR=str(kernel_dir), POCL_CACHE_DIR=str(cache_dir))
    programs = sorted({p for f in families for p in FAMILIES[f]})
    report_dir.mkdir(parents=True, exist_ok=True)
    running, failed, ran = [], [], 0

    def finish(program, proc, report):
        nonlocal ran
        try:
            proc.wait(timeout=max(1, timeout - (time.monotonic() - proc.started)))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            failed.append(f"{program} (timed out after {timeout} s)")
            return
        cases = []
        if report.is_file() and report.stat().st_size:
            try:
                cases = list(ET.parse(report).getroot().iter("testcase"))
            except ET.ParseError:
                cases = []
        if not cases:
            failed.append(f"{program} (ended with status {proc.returncode}, no report)")
            return
        for case in cases:
            ran += 1
            if case.find("failure") is not None or case.find("error") is not None:
                failed.append(case.get("name"))
        if proc.returncode < 0:
            failed.append(f"{program} (killed by signal {-proc.returncode})")

    for program in programs:
        exe = build / "tests" / program
        if not exe.is_file():
            raise RuntimeError(f"no test program {exe}: build the tests first")
        report = report_dir / f"{program}.xml"
        proc = subprocess.Popen([str(exe), "--reporter", "junit", "--out", str(report)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=str(build))
        proc.started = time.monotonic()
        running.append((program, proc, report))
        while len(running) >= jobs:
            finish(*running.pop(0))
    while running:
        finish(*running.pop(0))
    return failed, ran


def select(mutants, args, flags):
    if args.only:
        unknown = set(args.only) - {m.id for m in mutants}
        if unknown:
            raise MutantFileError(f"--only: no mutant named {', '.join(sorted(unknown))}")
        return [m for m in mutants if m.id in args.only]
    if args.sample:
        # One mutant per family (the first family a mutant names), chosen by a hash of --seed, so that
        # CI samples a different mutant of each family from one commit to the next.
        chosen, families = [], sorted({m.families[0] for m in mutants})
        for family in families:
            pool = [m for m in mutants
                    if m.families[0] == family and not m.equivalent and not missing_flags(m, flags)]
            if pool:
                h = int(hashlib.sha256(f"{args.seed}/{family}".encode()).hexdigest(), 16)
                chosen.append(pool[h % len(pool)])
        return chosen
    return mutants


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--build", default=str(ROOT / "build"), help="a configured and built tree")
    parser.add_argument("--mutants", default=str(MUTANTS))
    parser.add_argument("--only", nargs="+", help="run just these mutants")
    parser.add_argument("--sample", action="store_true", help="one mutant per family, chosen by --seed")
    parser.add_argument("--seed", default="0", help="what --sample hashes (CI passes the commit)")
    parser.add_argument("--list", action="store_true", help="check and list the mutants; run nothing")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--timeout", type=int, default=300, help="seconds a test case may take")
    parser.add_argument("--min-kills", type=int, default=1, help="fail when a mutant is killed by fewer")
    parser.add_argument("--markdown", help="also write the table as Markdown to FILE")
    args = parser.parse_args()

    kernels = ROOT / "kernels"
    try:
        mutants = parse_mutants(Path(args.mutants))
        for m in mutants:
            locate(m, kernels)
        flags = cpu_flags()
        chosen = select(mutants, args, flags)
    except MutantFileError as e:
        print(f"mutate: {e}", file=sys.stderr)
        return 2
    if args.list:
        for m in mutants:
            tag = f"  [equivalent: {m.equivalent}]" if m.equivalent else ""
            if m.requires:
                tag += f"  [requires {' '.join(m.requires)}" + \
                       (f"; skipped here: the CPU has no {' '.join(missing_flags(m, flags))}]"
                        if missing_flags(m, flags) else "]")
            print(f"{m.id:32} {m.file}:{m.line:<5} {' '.join(m.families):18} {m.reason}{tag}")
        print(f"{len(mutants)} mutants, {sum(1 for m in mutants if m.equivalent)} marked equivalent")
        return 0
    build = Path(args.build)
    if not (build / "CTestTestfile.cmake").is_file():
        print(f"mutate: {build} is not a built CMake tree (cmake -S . -B {build} && cmake --build {build})",
              file=sys.stderr)
        return 2

    for m in mutants:
        unknown = [f for f in m.families if f not in FAMILIES]
        if unknown:
            print(f"mutate: mutant {m.id}: unknown family {unknown[0]} (known: {', '.join(FAMILIES)})",
                  file=sys.stderr)
            return 2
    for m in chosen:
        m.skipped = missing_flags(m, flags)
    families_all = sorted({f for m in chosen if not m.skipped for f in m.families})
    with tempfile.TemporaryDirectory(prefix="bounce-mutate-") as tmp:
        tmp = Path(tmp)
        base_kernels, base_cache = tmp / "base" / "kernels", tmp / "base" / "pocl"
        shutil.copytree(kernels, base_kernels)
        base_cache.mkdir(parents=True)
        t0 = time.monotonic()
        failed, ran = [], 0
        if families_all:
            failed, ran = run_cases(build, families_all, base_kernels, base_cache, args.jobs, args.timeout,
                                    tmp / "base-report")
            print(f"baseline: {ran} cases of the families {' '.join(families_all)}, {len(failed)} failed "
                  f"({time.monotonic() - t0:.0f} s)", flush=True)
        if families_all and (ran == 0 or failed):
            print("mutate: the unmutated kernels must pass every selected case; failed: " +
                  ", ".join(failed), file=sys.stderr)
            return 2
        for i, m in enumerate(chosen):
            if m.skipped:
                print(f"{m.id:32} {verdict(m, args.min_kills)}", flush=True)
                continue
            work = tmp / f"m{i}"
            shutil.copytree(kernels, work / "kernels")
            shutil.copytree(base_cache, work / "pocl")
            target = work / "kernels" / m.file
            text = target.read_text()
            target.write_text(text.replace(m.old, m.new, 1))
            t0 = time.monotonic()
            m.killed_by, _ = run_cases(build, m.families, work / "kernels", work / "pocl", args.jobs,
                                       args.timeout, work / "report")
            m.seconds = time.monotonic() - t0
            shutil.rmtree(work)
            print(f"{m.id:32} {verdict(m, args.min_kills):10} {len(m.killed_by):3} cases  {m.seconds:5.0f} s",
                  flush=True)

    rows = table(chosen, args.min_kills)
    print()
    print("\n".join(rows))
    if args.markdown:
        Path(args.markdown).write_text("\n".join(rows) + "\n")
    bad = [m for m in chosen if verdict(m, args.min_kills) in ("SURVIVED", "FRAGILE")]
    killed = sum(1 for m in chosen if m.killed_by)
    skipped = sum(1 for m in chosen if m.skipped)
    print(f"\n{len(chosen)} mutants: {killed} killed, {sum(1 for m in chosen if m.equivalent)} marked "
          f"equivalent, {skipped} skipped (a CPU flag missing), {len(bad)} survived or killed by fewer "
          f"than {args.min_kills} cases")
    return 1 if bad else 0


def verdict(m, min_kills):
    if m.skipped:
        return f"skipped (the CPU has no {' '.join(m.skipped)})"
    if not m.killed_by:
        return "equivalent" if m.equivalent else "SURVIVED"
    if len(m.killed_by) < min_kills and not m.equivalent:
        return "FRAGILE"
    return "killed"


def table(chosen, min_kills):
    rows = ["| mutant | where | families | result | killed by |", "|---|---|---|---|---|"]
    for m in chosen:
        names = "; ".join(m.killed_by[:3]) + (f" (+{len(m.killed_by) - 3})" if len(m.killed_by) > 3 else "")
        if m.equivalent and not m.killed_by and not m.skipped:
            names = m.equivalent
        rows.append(f"| `{m.id}` | `{m.file}:{m.line}` | {' '.join(m.families)} | {verdict(m, min_kills)} "
                    f"({len(m.killed_by)}) | {names} |")
    return rows


if __name__ == "__main__":
    sys.exit(main())
