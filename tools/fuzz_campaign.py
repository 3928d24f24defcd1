#!/usr/bin/env python3
"""Black-box fuzz campaign for the `occtrack` CLI (Python 3.11 standard library only).

Usage:
    python3 tools/fuzz_campaign.py --cases 400 --seed 1 --binary target/release/occtrack --jobs 1

Every case gets its own fresh temporary directory (the process's cwd), RUST_BACKTRACE=0,
a timeout (30 s; 120 s for `paper`), a niceness of 10 and an address-space limit, and is
classified as PANIC, HANG, NONFINITE, UNCLEAR or OK (see classify()).  Cases are generated
up front from random.Random(f"{seed}:{index}") so that any single case can be re-run with
`--only INDEX` (add `--keep` to keep its temp dir and print its path).

Failures are printed (input truncated to 300 chars, command, exit code, stderr head) and
written to --failures (default fuzz-failures.json in the current folder).

An independent check of the binary beside crates/occtrack-cli/tests/fuzz.rs (not part of CI).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import io
import json
import math
import os
import random
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "examples"
CLASSES = ["PANIC", "HANG", "NONFINITE", "UNCLEAR", "OK"]
PLANNERS = ["robust", "hausman2016", "hold", "random", "lattice", "no-occlusion", "level-based"]
MEM_LIMIT = 4 << 30  # address-space cap per case: an allocation blow-up aborts instead of eating the machine


# --------------------------------------------------------------------------------------------
# Case model
# --------------------------------------------------------------------------------------------
@dataclass
class Case:
    idx: int
    gen: str                      # toml | scene | csv | flags
    desc: str                     # what was mutated, human readable
    args: list[str]               # argv after the binary; OUT is replaced by the out dir
    files: dict[str, bytes] = field(default_factory=dict)   # written into the case dir
    expect: list[str] = field(default_factory=list)          # tokens an error should name (any)
    stdout_mode: str = "pipe"     # pipe | devfull | closed | head1
    timeout: float = 30.0
    main_file: str | None = None  # which input file to show in the report

    def command_text(self, binary: str) -> str:
        cmd = " ".join(_shq(a) for a in [binary] + self.args)
        return cmd + {"pipe": "", "devfull": " > /dev/full", "closed": " | true",
                      "head1": " | head -c 1"}[self.stdout_mode]


def _shq(s: str) -> str:
    if s and re.fullmatch(r"[A-Za-z0-9_./=:,+-]+", s):
        return s
    return "'" + s.replace("'", "'\\''") + "'"


# --------------------------------------------------------------------------------------------
# TOML model of the defaults (tomllib reads; we write raw text ourselves)
# --------------------------------------------------------------------------------------------
def fmt_val(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if ("." in r or "e" in r or "n" in r) else r + ".0"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(fmt_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {fmt_val(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


class TomlDoc:
    """Sections in order; each is (name, is_array_of_tables, [ {key: raw_text} ... ])."""

    def __init__(self, data: dict):
        self.top: dict[str, str] = {}      # top-level keys (before any table)
        self.sections: list[list] = []
        for name, val in data.items():
            if isinstance(val, dict):
                self.sections.append([name, False, [{k: fmt_val(x) for k, x in val.items()}]])
            elif isinstance(val, list) and val and isinstance(val[0], dict):
                self.sections.append([name, True, [{k: fmt_val(x) for k, x in t.items()} for t in val]])
            else:
                self.top[name] = fmt_val(val)
        self.extra_text: list[str] = []    # raw text appended at the end

    def copy(self) -> "TomlDoc":
        d = TomlDoc({})
        d.top = dict(self.top)
        d.sections = [[n, a, [dict(t) for t in ts]] for n, a, ts in self.sections]
        d.extra_text = list(self.extra_text)
        return d

    def table(self, name: str, i: int = 0) -> dict:
        for n, a, ts in self.sections:
            if n == name:
                while len(ts) <= i:
                    ts.append({})
                return ts[i]
        self.sections.append([name, False, [{}]])
        return self.sections[-1][2][0]

    def render(self) -> str:
        out = [f"{k} = {v}" for k, v in self.top.items()]
        for n, a, ts in self.sections:
            for t in ts:
                out.append(f"\n[[{n}]]" if a else f"\n[{n}]")
                out.extend(f"{k} = {v}" for k, v in t.items())
        out.extend(self.extra_text)
        return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------
# Value pools
# --------------------------------------------------------------------------------------------
NUM_POOL = ["0", "-1", "1e-300", "1e-12", "1e12", "1e23", "1e100", "1e308", "-1e308", "nan", "inf",
            "-inf", "18446744073709551615", "1000000000", "-0.0", "5e-324", "2", "0.5",
            "1.7976931348623157e308", "9223372036854775807", "-9223372036854775808", "-1e-300",
            "+nan", "-nan"]
WRONG_TYPES = ['"abc"', '""', "true", "[1, 2]", "[]", "{ a = 1 }", "1979-05-27T07:32:00Z", '"1.0"']
STR_VARIANTS = {
    "trace_scaling": ["raw", "reference"],
    "target_block": ["full", "position"],
    "kind": ["figure-eight", "spiral", "random-walk", "csv"],
}


def pick_number(rng: random.Random) -> str:
    return rng.choice(NUM_POOL) if rng.random() < 0.85 else rng.choice(WRONG_TYPES)


def mutate_vec(rng: random.Random, default: list, is_range: bool) -> tuple[str, str]:
    v = list(default)
    choice = rng.randrange(10)
    if choice == 0:
        return fmt_val(v + [1.0]), "too long"
    if choice == 1:
        return fmt_val(v[:-1]), "too short"
    if choice == 2:
        return "[]", "empty"
    if choice == 3:
        return "[" + ", ".join(fmt_val(v) for _ in range(2)) + "]", "nested"
    if choice == 4 and is_range:
        return fmt_val([v[1], v[0]]), "reversed range"
    if choice == 5 and is_range:
        return fmt_val([v[0], v[0]]), "empty range"
    if choice == 6:
        return "[" + ", ".join(['"a"'] * len(v)) + "]", "strings"
    items = [fmt_val(x) for x in v]
    if not items:
        # An empty default (e.g. communication.kill): give it one extreme element.
        return "[" + rng.choice(NUM_POOL) + "]", "element added"
    k = rng.randrange(len(items))
    items[k] = rng.choice(NUM_POOL)
    return "[" + ", ".join(items) + "]", f"element {k} extreme"


def mutate_body(rng: random.Random) -> tuple[str, str]:
    sq = [[-0.15, -0.15], [0.15, -0.15], [0.15, 0.15], [-0.15, 0.15]]
    options = [
        ([[x, y, 0.0] for x, y in sq], "3-coordinate vertices"),
        ([], "empty body"),
        ([[0.0, 0.0]], "one vertex"),
        ([[0.0, 0.0], [0.1, 0.0]], "two vertices"),
        ([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]], "collinear"),
        ([[-0.15, -0.15], [0.15, 0.15], [0.15, -0.15], [-0.15, 0.15]], "bowtie (self-intersecting)"),
        (list(reversed(sq)), "clockwise"),
        (sq + [sq[0]], "closing duplicate vertex"),
        ([[x * 1e100, y * 1e100] for x, y in sq], "huge (1e100 scale)"),
        ([[x * 1e-300, y * 1e-300] for x, y in sq], "tiny (1e-300 scale)"),
        ([[x * 1e6, y * 1e6] for x, y in sq], "large (1e6 scale)"),
        ([[float("nan"), 0.0]] + sq[1:], "nan vertex"),
        ([[math.cos(2 * math.pi * i / 500) * 0.15, math.sin(2 * math.pi * i / 500) * 0.15] for i in range(500)],
         "500-gon"),
        ([[x + 5.0, y + 5.0] for x, y in sq], "offset from origin"),
        ([[0.0, 0.0]] * 4, "all vertices equal"),
    ]
    v, d = rng.choice(options)
    return fmt_val(v), d


def mutate_positions(rng: random.Random) -> tuple[str, str]:
    options = [
        ([[0.3, 0.0, 1.0], [-0.15, 0.26, 2.0], [-0.15, -0.26, 3.0]], "valid 3"),
        ([[0.3, 0.0, 1.0], [-0.15, 0.26, 2.0]], "2 positions (count 3)"),
        ([[0.3, 0.0, 1.0]] * 3, "identical positions"),
        ([[0.3, 0.0], [-0.15, 0.26], [-0.15, -0.26]], "2-coordinate positions"),
        ([[0.3, 0.0, 1.0, 1.0]] * 3, "4-coordinate positions"),
        ([[1e6, 0.0, 1.0], [0.0, 1e6, 2.0], [0.0, 0.0, 1e6]], "far outside workspace"),
        ([[0.3, 0.0, 0.0], [-0.15, 0.26, -1.0], [-0.15, -0.26, 0.1]], "below floor"),
        ([[0.0, 0.0, 4.0]] * 3, "at the camera"),
        ([], "empty"),
        ([[float("nan"), 0.0, 1.0], [0.0, 0.0, 2.0], [0.1, 0.1, 3.0]], "nan coordinate"),
        ([[float("inf"), 0.0, 1.0], [0.0, 0.0, 2.0], [0.1, 0.1, 3.0]], "inf coordinate"),
    ]
    v, d = rng.choice(options)
    return fmt_val(v), d


SCALES = [0.0, 1e-9, 1e-3, 0.1, 0.5, 2.0, 10.0, 1e3, 1e6, -1.0]


def mutate_scalar(rng: random.Random, key: str, default, plausible: float = 0.35) -> tuple[str, str]:
    if isinstance(default, (int, float)) and not isinstance(default, bool) and rng.random() < plausible:
        k = rng.choice(SCALES)
        base = default if default != 0 else 1.0
        v = base * k
        if isinstance(default, int):
            v = int(max(-(2 ** 40), min(2 ** 40, v)))
        return fmt_val(v), f"default x {k:g}"
    if isinstance(default, bool):
        return rng.choice(["false", "true", "1", '"yes"', "[]"]), "bool"
    if isinstance(default, str):
        pool = STR_VARIANTS.get(key, []) + ['"zz"', '""', '"FULL"', "1", "true", "[]", '"' + "x" * 5000 + '"']
        return rng.choice(pool), "string/enum"
    if isinstance(default, int):
        return rng.choice(NUM_POOL + ["3.5", "-3", "1_000_000", "0x10"] + WRONG_TYPES), "int"
    return pick_number(rng), "float"


class TomlGen:
    def __init__(self, defaults_text: str):
        self.defaults_text = defaults_text
        self.data = tomllib.loads(defaults_text)
        self.doc = TomlDoc(self.data)
        # mutation targets: (section, index, key, default)
        self.targets = []
        for name, val in self.data.items():
            tables = val if isinstance(val, list) else [val]
            for i, t in enumerate(tables):
                for k, x in t.items():
                    self.targets.append((name, i, k, x))
        self.targets += [("team", 0, "positions", None), ("workspace", 0, "ceiling", 1.0),
                         ("trajectory", 0, "csv", "path")]

    def mutate_field(self, rng, doc: TomlDoc, files: dict, plausible: float = 0.35) -> tuple[str, list[str]]:
        sec, i, key, default = rng.choice(self.targets)
        t = doc.table(sec, i)
        if key == "body":
            raw, d = mutate_body(rng)
        elif key == "positions":
            raw, d = mutate_positions(rng)
        elif key == "csv":
            files["target.csv"] = (EXAMPLES / "target.csv").read_bytes()
            raw = rng.choice(['"target.csv"', '"missing.csv"', '"."', '""', '"/dev/null"', '"/proc/x"'])
            d = "path"
            if rng.random() < 0.6:
                doc.table("trajectory")["kind"] = '"csv"'
        elif isinstance(default, list):
            raw, d = mutate_vec(rng, default, key in ("x", "y"))
        else:
            raw, d = mutate_scalar(rng, key, default, plausible)
        t[key] = raw
        label = f"{sec}[{i}].{key}" if sec == "cameras" else f"{sec}.{key}"
        expect = [f"{sec}.{key}", f"{sec}[{i}].{key}", key if len(key) > 2 else f"`{key}`",
                  f"{key} ="]
        if sec == "cameras":
            expect.append("cameras")
        return f"{label} = {raw[:80]} ({d})", expect

    def structural(self, rng, doc: TomlDoc) -> tuple[str, list[str], str | None]:
        """Returns (desc, expect, raw_override_text or None)."""
        kind = rng.randrange(13)
        names = [n for n, a, _ in doc.sections if not a]
        if kind == 0:
            s = rng.choice(names)
            doc.extra_text.append(f"\n[{s}]\n")
            return f"duplicated section [{s}]", [s, "duplicate"], None
        if kind == 1:
            s = rng.choice(names)
            doc.table(s)["bogus_key"] = "1"
            return f"unknown key {s}.bogus_key", ["bogus_key"], None
        if kind == 2:
            doc.extra_text.append("\n[bogus_section]\nvalue = 1\n")
            return "unknown section [bogus_section]", ["bogus_section"], None
        if kind == 3:
            s = rng.choice(names)
            k = rng.choice(list(doc.table(s)))
            doc.extra_text.append(f"\n# dup\n")
            doc.table(s)[k + " = 1\n" + k] = doc.table(s)[k]
            return f"duplicated key {s}.{k}", [k, "duplicate"], None
        if kind == 4:
            text = doc.render()
            cut = rng.randrange(1, len(text))
            return f"truncated at byte {cut}", ["line"], text[:cut]
        if kind == 5:
            return "BOM prefix", ["line", "BOM"], "\ufeff" + doc.render()
        if kind == 6:
            return "empty file", ["line"], ""
        if kind == 7:
            return "CRLF line endings", ["line"], doc.render().replace("\n", "\r\n")
        if kind == 8:
            doc.top["cameras"] = "[]"
            doc.sections = [s for s in doc.sections if s[0] != "cameras"]
            return "zero cameras (cameras = [])", ["cameras", "camera"], None
        if kind == 9:
            for sec in doc.sections:
                if sec[0] == "cameras":
                    n = rng.choice([2, 8, 64])
                    sec[2] = [{"position": fmt_val([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 6)])}
                              for _ in range(n)]
                    return f"{n} cameras", ["cameras"], None
        if kind == 10:
            for sec in doc.sections:
                if sec[0] == "cameras":
                    sec[2] = [{}]
                    return "camera without position", ["cameras", "position"], None
        if kind == 11:
            keep = rng.sample(names, rng.randint(0, len(names)))
            doc.sections = [s for s in doc.sections if s[0] in keep or s[1]]
            return f"partial defaults ({len(keep)} sections)", ["line"], None
        # non-UTF-8 byte inside a comment / value
        return "non-UTF-8 byte", ["line", "UTF-8", "utf-8"], doc.render().replace("[sensor]", "[sensor]\n# \udcff")

    def make(self, rng: random.Random, idx: int, paper_ok: bool) -> Case:
        doc = self.doc.copy()
        files: dict[str, bytes] = {}
        descs, expect = [], []
        raw_text = None
        if not paper_ok and rng.random() < 0.2:
            d, e, raw_text = self.structural(rng, doc)
            descs.append(d)
            expect += e
        if raw_text is None:
            n_mut = 1 if paper_ok else (rng.randint(1, 3) if not descs else rng.randint(0, 1))
            for _ in range(n_mut):
                d, e = self.mutate_field(rng, doc, files, 0.8 if paper_ok else 0.35)
                descs.append(d)
                expect += e
            raw_text = doc.render()
        files["scenario.toml"] = raw_text.encode("utf-8", "surrogateescape")
        # the baselines.* settings only matter to the sampling / level-based planners
        sampling = any(d.startswith("baselines.") for d in descs)
        r = rng.random()
        if paper_ok:
            args = ["paper", "--runs", "2", "--steps", "10", "--jobs", "1", "--config", "scenario.toml",
                    "--out", "OUT", "--no-timing"]
            timeout = 120.0
        elif r < 0.18:
            files["scene.json"] = (EXAMPLES / "scene.json").read_bytes()
            args = ["visibility", "--scene", "scene.json", "--config", "scenario.toml"]
            timeout = 30.0
        else:
            args = ["run", "--config", "scenario.toml", "--steps", "5", "--out", "OUT", "--no-timing"]
            if sampling and rng.random() < 0.8:
                args += ["--planner", rng.choice(["random", "lattice", "level-based"])]
            elif rng.random() < 0.6:
                args += ["--planner", rng.choice(PLANNERS)]
            if rng.random() < 0.1:
                args += ["--as-published"]
            timeout = 30.0
        return Case(idx, "toml", "; ".join(descs), args, files, expect, timeout=timeout,
                    main_file="scenario.toml")


# --------------------------------------------------------------------------------------------
# Scene JSON
# --------------------------------------------------------------------------------------------
def scene_case(rng: random.Random, idx: int) -> Case:
    def valid_team(n):
        return [[round(rng.uniform(-2.5, 2.5), 3), round(rng.uniform(-2.5, 2.5), 3),
                 round(rng.uniform(0.5, 3.5), 3)] for _ in range(n)]

    base = {"quadrotors": valid_team(rng.randint(1, 6)), "target": [round(rng.uniform(-1, 1), 3),
                                                                    round(rng.uniform(-1, 1), 3)]}
    kind = rng.randrange(22)
    expect = ["quadrotors", "target", "line", "column"]
    text = None
    if kind in (0, 1, 2):
        desc = "valid"
    elif kind == 3:
        e = rng.choice(["1e6", "1e100", "1e300", "-1e300", "1e-300", "5e-324", "1.7976931348623157e308"])
        n = len(base["quadrotors"])
        text = json.dumps(base).replace(json.dumps(base["quadrotors"][rng.randrange(n)][rng.randrange(3)]), e, 1)
        desc = f"extreme coordinate {e}"
    elif kind == 4:
        e = rng.choice(["1e6", "1e100", "1e300", "-1e300", "1e-300"])
        text = json.dumps({"quadrotors": base["quadrotors"], "target": "__T__"}).replace('"__T__"', f"[{e}, {e}]")
        desc = f"extreme target {e}"
    elif kind == 5:
        tok = rng.choice(['"NaN"', '"nan"', "NaN", "Infinity", "-Infinity", '"inf"', "1e400", "-1e400", "null"])
        text = json.dumps(base).replace(json.dumps(base["quadrotors"][0][0]), tok, 1)
        desc = f"non-finite token {tok}"
    elif kind == 6:
        shape = rng.randrange(8)
        q = base["quadrotors"]
        variants = [
            ({"quadrotors": [p[:2] for p in q], "target": base["target"]}, "2-coordinate quadrotors"),
            ({"quadrotors": [p + [1.0] for p in q], "target": base["target"]}, "4-coordinate quadrotors"),
            ({"quadrotors": q, "target": base["target"] + [0.0]}, "3-coordinate target"),
            ({"quadrotors": q, "target": 0.0}, "scalar target"),
            ({"quadrotors": {"a": [0, 0, 1]}, "target": base["target"]}, "quadrotors as object"),
            ({"quadrotors": q}, "missing target"),
            ({"target": base["target"]}, "missing quadrotors"),
            ({"quadrotors": q, "target": base["target"], "extra": 1}, "extra key"),
        ]
        v, desc = variants[shape]
        text = json.dumps(v)
    elif kind == 7:
        v = rng.choice([({"quadrotors": [], "target": base["target"]}, "empty quadrotors"),
                        ({"quadrotors": base["quadrotors"], "target": []}, "empty target"),
                        ({"quadrotors": [[]], "target": base["target"]}, "empty quadrotor"),
                        ({}, "empty object")])
        text, desc = json.dumps(v[0]), v[1]
    elif kind == 8:
        n = rng.choice([200, 201, 300])
        text = json.dumps({"quadrotors": [[rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.5, 3.5)]
                                          for _ in range(n)], "target": [0, 0]})
        desc = f"{n} quadrotors"
    elif kind == 9:
        text = "\ufeff" + json.dumps(base)
        desc = "BOM prefix"
    elif kind == 10:
        text = json.dumps(base) + rng.choice([" garbage", "}", "\n{}", ",", "\x00"])
        desc = "trailing garbage"
    elif kind == 11:
        data = json.dumps(base).encode()
        data = data[:5] + b"\xff\xfe" + data[5:]
        return Case(idx, "scene", "non-UTF-8 bytes", ["visibility", "--scene", "scene.json"],
                    {"scene.json": data}, expect + ["UTF-8", "utf-8"], main_file="scene.json")
    elif kind == 12:
        q = base["quadrotors"][0]
        text = json.dumps({"quadrotors": [q, q, q], "target": base["target"]})
        desc = "coincident quadrotors"
    elif kind == 13:
        t = base["target"]
        text = json.dumps({"quadrotors": [[t[0], t[1], 0.0], [0.0, 0.0, 4.0], [0, 0, -1]], "target": t})
        desc = "quadrotor on target / at camera / below ground"
    elif kind == 14:
        text = rng.choice(["", "null", "[]", "[[0,0,1]]", "{", '"x"', "[" * 5000 + "]" * 5000])
        desc = "degenerate document"
    elif kind == 15:
        text = json.dumps(base).replace(json.dumps(base["quadrotors"][0][0]), "1" * 400, 1)
        desc = "400-digit number"
    elif kind == 16:
        return Case(idx, "scene", "missing scene file", ["visibility", "--scene", "nope.json"], {}, expect + ["nope.json"])
    elif kind == 17:
        return Case(idx, "scene", "scene is a directory", ["visibility", "--scene", "."], {}, expect + ["."])
    elif kind == 18:
        text = json.dumps({"quadrotors": [[0, 0, 1], [0, 0, 1 + 1e-12], [1e-300, 0, 2]], "target": [0, 0]})
        desc = "nearly coincident"
    elif kind == 19:
        text = json.dumps(base, indent=2).replace("\n", "\r\n")
        desc = "CRLF pretty"
    elif kind == 20:
        text = json.dumps({"quadrotors": base["quadrotors"], "target": base["target"], "quadrotors ": []})
        desc = "near-duplicate key"
    else:
        text = '{"quadrotors": %s, "quadrotors": [], "target": %s}' % (json.dumps(base["quadrotors"]),
                                                                       json.dumps(base["target"]))
        desc = "duplicate key"
    if text is None:
        text = json.dumps(base)
    files = {"scene.json": text.encode("utf-8")}
    args = ["visibility", "--scene", "scene.json"]
    if rng.random() < 0.15:
        files["scenario.toml"] = b"[[cameras]]\nposition = [0.0, 0.0, 4.0]\n[[cameras]]\nposition = [2.0, 2.0, 5.0]\n"
        args += ["--config", "scenario.toml"]
    mode = rng.choices(["pipe", "closed", "head1", "devfull"], [0.85, 0.05, 0.05, 0.05])[0]
    if mode != "pipe":
        desc += f" [stdout {mode}]"
        expect = expect + ["stdout", "pipe", "write"]
    return Case(idx, "scene", desc, args, files, expect, stdout_mode=mode, main_file="scene.json")


# --------------------------------------------------------------------------------------------
# Trajectory CSV
# --------------------------------------------------------------------------------------------
def csv_case(rng: random.Random, idx: int) -> Case:
    rows = [(round(0.2 * i, 3), round(0.6 * math.cos(0.3 * i), 4), round(0.6 * math.sin(0.3 * i), 4))
            for i in range(rng.randint(2, 60))]
    header = "t,x,y"
    kind = rng.randrange(20)

    def body(rs, hdr=header, sep=",", nl="\n"):
        lines = ([hdr] if hdr is not None else []) + [sep.join(str(v) for v in r) for r in rs]
        return nl.join(lines) + nl

    if kind in (0, 1):
        text, desc = body(rows), "valid"
    elif kind == 2:
        rs = list(rows)
        i = rng.randrange(1, len(rs))
        rs[i] = (rs[i - 1][0] - 0.1,) + rs[i][1:]
        text, desc = body(rs), "non-monotone t"
    elif kind == 3:
        rs = list(rows)
        i = rng.randrange(1, len(rs))
        rs[i] = (rs[i - 1][0],) + rs[i][1:]
        text, desc = body(rs), "duplicate t"
    elif kind == 4:
        text, desc = body(rows[:1]), "one row"
    elif kind == 5:
        text, desc = rng.choice([("", "empty file"), ("t,x,y\n", "header only"), ("\n\n", "blank lines")])
    elif kind == 6:
        text, desc = body([r[:2] for r in rows], "t,x"), "missing column"
    elif kind == 7:
        text, desc = body([r + (1.0,) for r in rows], "t,x,y,z"), "extra column"
    elif kind == 8:
        e = rng.choice(["1e300", "-1e300", "1e308", "1e100", "1e6", "5e-324", "1.7976931348623157e308"])
        rs = [list(map(str, r)) for r in rows]
        rs[rng.randrange(len(rs))][rng.randrange(1, 3)] = e
        text, desc = body(rs), f"huge value {e}"
    elif kind == 9:
        tok = rng.choice(["nan", "NaN", "inf", "-inf", "infinity", "", " ", "1e400", "0x10", "1,5"])
        rs = [list(map(str, r)) for r in rows]
        rs[rng.randrange(len(rs))][rng.randrange(0, 3)] = tok
        text, desc = body(rs), f"token {tok!r}"
    elif kind == 10:
        text, desc = body(rows, None), "header missing"
    elif kind == 11:
        text, desc = "\ufeff" + body(rows), "BOM"
    elif kind == 12:
        text, desc = body(rows, nl="\r\n"), "CRLF line endings"
    elif kind == 13:
        text, desc = body([(r[0] * 1e300,) + r[1:] for r in rows]), "huge t"
    elif kind == 14:
        text, desc = body([(r[0] + 1000.0,) + r[1:] for r in rows]), "t starts at 1000"
    elif kind == 15:
        text, desc = body([(r[0] - 5.0,) + r[1:] for r in rows]), "negative t"
    elif kind == 16:
        text, desc = body(rows, "x,y,t"), "columns reordered header"
    elif kind == 17:
        text, desc = body(rows, sep=";", hdr="t;x;y"), "semicolon separated"
    elif kind == 18:
        text, desc = body([(r[0] * 1e-12,) + r[1:] for r in rows]), "t spacing 2e-13"
    else:
        text, desc = body(rows) + "0.1,0.1\n", "ragged last row"
    files = {"traj.csv": text.encode("utf-8")}
    args = ["run", "--trajectory-csv", "traj.csv", "--steps", rng.choice(["5", "5", "5", "40"]), "--out", "OUT",
            "--no-timing"]
    if rng.random() < 0.3:
        args += ["--planner", rng.choice(PLANNERS)]
    expect = ["line", "row", "column", "header", "field"]
    return Case(idx, "csv", desc, args, files, expect, main_file="traj.csv")


# --------------------------------------------------------------------------------------------
# Flags
# --------------------------------------------------------------------------------------------
FLAG_POOLS = {
    "--quadrotors": (["1", "3", "5"], ["0", "50", "201", "-1", "abc", "", "18446744073709551616", "1e3"]),
    "--horizon": (["1", "2", "4"], ["0", "50", "-1", "abc", "1000000", "18446744073709551616", "2.5"]),
    "--steps": (["1", "5", "20"], ["0", "1000001", "-5", "abc", "18446744073709551616"]),
    "--seed": (["0", "7", "18446744073709551615"], ["-1", "18446744073709551616", "abc", "0x10"]),
    "--planner": (PLANNERS, ["nonsense", "", "ROBUST", "robust "]),
    "--trajectory": (["figure-eight", "spiral", "random-walk"], ["nonsense", "csv", ""]),
}


def flags_case(rng: random.Random, idx: int) -> Case:
    kind = rng.randrange(10)
    files: dict[str, bytes] = {}
    weird: list[str] = []
    mode = "pipe"
    if kind <= 4:
        args = ["run", "--out", "OUT", "--no-timing"]
        chosen = rng.sample(list(FLAG_POOLS), rng.randint(1, 3))
        if "--steps" not in chosen:
            args += ["--steps", "5"]
        for f in chosen:
            good, bad = FLAG_POOLS[f]
            if rng.random() < 0.5:
                v = rng.choice(bad)
                weird.append(f)
            else:
                v = rng.choice(good)
            # avoid slow-but-valid combinations (big team and long horizon and many steps)
            args += [f, v]
        if "--quadrotors" in chosen and args[args.index("--quadrotors") + 1] == "50":
            args[args.index("--steps") + 1] = "2"
        r = rng.random()
        if r < 0.12:
            args += ["--bogus"]
            weird.append("--bogus")
        elif r < 0.2:
            args += ["--as-published", "--as-published"]
            weird.append("--as-published")
        elif r < 0.3:
            files["traj.csv"] = (EXAMPLES / "target.csv").read_bytes()
            args += ["--trajectory-csv", "traj.csv", "--trajectory", "spiral"]
            weird += ["--trajectory-csv", "--trajectory"]
        desc = "run flags " + " ".join(args[1:])
    elif kind == 5:
        dest = rng.choice(["/dev/full", "afile", "/proc/x", "/proc/x/y", "", "/dev/null", "ro/sub",
                           "OUT/a/b/c"])
        files["afile"] = b"not a directory\n"
        args = ["run", "--steps", "3", "--no-timing", "--out", dest]
        if dest == "ro/sub":
            files["ro/.keep"] = b""
        weird = ["--out", dest or "--out", "out"]
        desc = f"--out {dest!r}"
    elif kind == 6:
        sub = rng.choice(["defaults", "visibility", "run", "paper"])
        mode = rng.choice(["devfull", "closed", "head1"])
        if sub == "defaults":
            args = ["defaults"]
        elif sub == "visibility":
            files["scene.json"] = json.dumps({"quadrotors": [[0.05 * i, 0.02 * i, 1 + 0.01 * i] for i in range(120)],
                                              "target": [0, 0]}).encode()
            args = ["visibility", "--scene", "scene.json"]
        elif sub == "run":
            args = ["run", "--steps", "3", "--out", "OUT", "--no-timing"]
        else:
            args = ["paper", "--runs", "1", "--steps", "3", "--jobs", "1", "--out", "OUT", "--no-timing"]
        weird = ["stdout", "write", "pipe"]
        desc = f"{sub} with stdout {mode}"
    elif kind == 7:
        v = rng.choice([["--runs", "0"], ["--runs", "-1"], ["--runs", "abc"], ["--jobs", "1000"], ["--jobs", "-1"],
                        ["--steps", "0"], ["--steps", "1"], ["--runs", "1", "--steps", "2"], ["--jobs", "0"]])
        args = ["paper", "--out", "OUT", "--no-timing"] + v
        if "--runs" not in v:
            args += ["--runs", "1"]
        if "--steps" not in v:
            args += ["--steps", "3"]
        if "--jobs" not in v:
            args += ["--jobs", "1"]
        weird = [v[0]]
        desc = "paper " + " ".join(v)
    elif kind == 8:
        args = rng.choice([["run"], ["paper"], ["visibility"], ["bogus"], [], ["run", "--out"],
                           ["--version"], ["help", "run"], ["run", "--out", "OUT", "extra_positional"],
                           ["visibility", "--scene", "s.json", "--config"], ["defaults", "--bogus"],
                           ["run", "--out", "OUT", "--steps", "3", "--config", "/dev/null"],
                           ["run", "--out", "OUT", "--steps", "3", "--config", "/proc/x"],
                           ["run", "--out", "OUT", "--steps", "3", "--config", "."]])
        weird = [a for a in args if a.startswith("-")] + [a for a in args if not a.startswith("-")]
        weird += ["Usage", "required", "config", "scene"]
        desc = "cli shape " + " ".join(args)
    else:
        args = ["stress", "--out", "OUT", "--no-timing", "--runs", rng.choice(["0", "-1", "abc"]), "--jobs", "1"]
        weird = ["--runs"]
        desc = "stress " + " ".join(args[1:])
    expect = weird + [w.lstrip("-") for w in weird if w.startswith("--")]
    return Case(idx, "flags", desc, args, files, expect, stdout_mode=mode, timeout=30.0)


# --------------------------------------------------------------------------------------------
# Execution
# --------------------------------------------------------------------------------------------
def _preexec():
    os.setsid()
    try:
        os.nice(10)
    except OSError:
        pass
    resource.setrlimit(resource.RLIMIT_AS, (MEM_LIMIT, MEM_LIMIT))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


@dataclass
class Result:
    case: Case
    cls: str
    reasons: list[str]
    rc: int | None
    stderr: str
    seconds: float
    workdir: str


def run_case(case: Case, binary: str, keep: bool) -> Result:
    # A random suffix can spell "nan" or "inf", which the non-finite check would find in the
    # paths the binary prints: use a fixed, digit-only name.
    work = os.path.join(tempfile.gettempdir(), f"occfz{case.idx:04d}_{os.getpid()}")
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    out_dir = os.path.join(work, "out")
    try:
        for name, data in case.files.items():
            p = os.path.join(work, name)
            os.makedirs(os.path.dirname(p), exist_ok=True)
            with open(p, "wb") as fh:
                fh.write(data)
        if "ro/.keep" in case.files:
            os.chmod(os.path.join(work, "ro"), 0o555)
        args = [a.replace("OUT", out_dir) for a in case.args]
        env = dict(os.environ)
        env["RUST_BACKTRACE"] = "0"
        env["RUST_LIB_BACKTRACE"] = "0"
        t0 = time.monotonic()
        stdout_data = b""
        timed_out = False
        if case.stdout_mode == "devfull":
            out_f = open("/dev/full", "wb")
            stdout_arg = out_f
        else:
            out_f = None
            stdout_arg = subprocess.PIPE
        proc = subprocess.Popen([binary] + args, cwd=work, env=env, stdin=subprocess.DEVNULL,
                                stdout=stdout_arg, stderr=subprocess.PIPE, preexec_fn=_preexec)
        if out_f:
            out_f.close()
        err_chunks: list[bytes] = []
        t_err = threading.Thread(target=lambda: err_chunks.append(proc.stderr.read()), daemon=True)
        t_err.start()
        out_chunks: list[bytes] = []
        if case.stdout_mode == "closed":
            proc.stdout.close()
        elif case.stdout_mode == "head1":
            def head1():
                out_chunks.append(proc.stdout.read(1))
                proc.stdout.close()
            t_out = threading.Thread(target=head1, daemon=True)
            t_out.start()
        elif case.stdout_mode == "pipe":
            t_out = threading.Thread(target=lambda: out_chunks.append(proc.stdout.read()), daemon=True)
            t_out.start()
        try:
            proc.wait(timeout=case.timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
        t_err.join(5)
        if case.stdout_mode in ("pipe", "head1"):
            t_out.join(5)
        secs = time.monotonic() - t0
        stderr = b"".join(err_chunks).decode("utf-8", "replace")
        stdout_data = b"".join(out_chunks)
        cls, reasons = classify(case, proc.returncode, timed_out, stderr, stdout_data, out_dir)
        return Result(case, cls, reasons, proc.returncode, stderr, secs, work)
    finally:
        if not keep:
            ro = os.path.join(work, "ro")
            if os.path.isdir(ro):
                os.chmod(ro, 0o755)
            shutil.rmtree(work, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# Classification
# --------------------------------------------------------------------------------------------
NONFINITE_RE = re.compile(r"(?<![A-Za-z_])([-+]?(?:nan|NaN|NAN|inf|Inf|INF|infinity|Infinity))(?![A-Za-z_])")
# keys whose JSON null / CSV empty cell is by design: timing columns under --no-timing, the drift
# ratio of episodes too short to define it, pair metrics of a one-robot team, unset Option settings
NULL_OK_KEYS = re.compile(r"(^|\.)(drift_ratio|plan_time_ms|plan_time_mean_ms|plan_time_p95_ms|mean_plan_time_ms|"
                          r"optimizer_step_ms|value_evaluation_ms|gradient_evaluation_ms|"
                          r"min_separation_m|min_clearance_m|settings\.team\.positions|"
                          r"settings\.workspace\.ceiling|settings\.trajectory\.csv|positions|ceiling|csv|"
                          r"samples|converged_share)$")
EMPTY_OK_COLS = re.compile(r"^(drift_ratio|plan_time_ms|plan_time_mean_ms|plan_time_p95_ms|mean_plan_time_ms|"
                           r"min_separation_m|min_clearance_m|samples|converged_share|.*_ms|"
                           r".*_ci|.*_ci_m|.*_ci95)$")  # *_ci, *_ci95: confidence interval, undefined for a single run


def check_json_text(text: str, where: str) -> list[str]:
    bad = []

    def const(tok):
        bad.append(f"{where}: JSON literal {tok}")
        return float("nan")

    try:
        doc = json.loads(text, parse_constant=const)
    except json.JSONDecodeError as e:
        return [f"{where}: invalid JSON ({e})"]

    def walk(v, path):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{path}.{k}" if path else k)
        elif isinstance(v, list):
            for x in v:
                walk(x, path + "[]")
        elif v is None:
            if not NULL_OK_KEYS.search(path):
                bad.append(f"{where}: null at {path}")
        elif isinstance(v, float) and not math.isfinite(v):
            bad.append(f"{where}: non-finite number at {path}")

    walk(doc, "")
    return bad[:5]


def check_csv_text(text: str, where: str, extra_ok: frozenset = frozenset()) -> list[str]:
    bad = []
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return []
    hdr = rows[0]
    for ln, row in enumerate(rows[1:], start=2):
        for col, v in zip(hdr, row):
            s = v.strip()
            if s == "":
                if not EMPTY_OK_COLS.match(col) and col not in extra_ok:
                    bad.append(f"{where}:{ln}: empty {col}")
                continue
            if NONFINITE_RE.fullmatch(s):
                bad.append(f"{where}:{ln}: {col}={s}")
                continue
            try:
                f = float(s)
                if not math.isfinite(f):
                    bad.append(f"{where}:{ln}: {col}={s} (not finite)")
            except ValueError:
                pass
        if len(bad) >= 5:
            break
    return bad


def check_text(text: str, where: str) -> list[str]:
    bad = []
    for ln, line in enumerate(text.splitlines(), 1):
        m = NONFINITE_RE.search(line)
        if m:
            s = max(0, m.start() - 60)
            bad.append(f"{where}:{ln}: ...{line[s:m.end() + 30].strip()}...")
            if len(bad) >= 3:
                break
    return bad


def check_outputs(stdout: bytes, out_dir: str, json_stdout: bool, csv_extra_ok: frozenset) -> list[str]:
    bad = []
    so = stdout.decode("utf-8", "replace")
    if so.strip():
        bad += check_json_text(so, "stdout") if json_stdout else check_text(so, "stdout")
    if os.path.isdir(out_dir):
        for root, _, names in os.walk(out_dir):
            for n in sorted(names):
                p = os.path.join(root, n)
                rel = os.path.relpath(p, out_dir)
                try:
                    text = open(p, encoding="utf-8", errors="replace").read()
                except OSError as e:
                    bad.append(f"{rel}: unreadable ({e})")
                    continue
                if n.endswith(".json"):
                    bad += check_json_text(text, rel)
                elif n.endswith(".csv"):
                    bad += check_csv_text(text, rel, csv_extra_ok)
                elif n.endswith(".md") or n.endswith(".svg"):
                    bad += check_text(text, rel)
    return bad


def cause_lines(stderr: str) -> list[str]:
    out = []
    for line in stderr.splitlines():
        s = line.strip()
        s = re.sub(r"^(Error:|error:|\d+:)\s*", "", s)
        if len(s) < 12 or s.startswith("|") or re.match(r"^\d+ \|", s) or s == "Caused by:":
            continue
        out.append(s)
    return out


def _flag(args: list[str], name: str):
    return args[args.index(name) + 1] if name in args[:-1] else None


def classify(case: Case, rc, timed_out: bool, stderr: str, stdout: bytes, out_dir: str):
    if timed_out:
        return "HANG", [f"timeout after {case.timeout:.0f} s"]
    if "panicked" in stderr:
        m = re.search(r"panicked at ([^\n]*)\n([^\n]*)", stderr)
        return "PANIC", [("panicked at " + m.group(1) + ": " + m.group(2)) if m else "panicked"]
    if rc == 101:
        return "PANIC", ["exit code 101"]
    if rc is not None and rc < 0:
        sig = -rc
        if sig == signal.SIGPIPE and case.stdout_mode in ("closed", "head1"):
            pass  # killed by SIGPIPE on a closed pipe: the conventional quiet exit
        else:
            name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else str(sig)
            return "PANIC", [f"killed by signal {name}" + (": " + stderr.strip()[:120] if stderr.strip() else "")]
    if case.stdout_mode in ("closed", "head1") and re.search(r"(?i)broken pipe|os error 32|EPIPE", stderr):
        return "UNCLEAR", ["not quiet on a closed stdout pipe: " + stderr.strip().splitlines()[0][:120]]
    if rc == 0 or (rc is not None and rc < 0):
        json_stdout = case.args[:1] == ["visibility"] and case.stdout_mode == "pipe"
        # the hold planner does not optimise, so its plan_cost column is empty by design
        extra = frozenset({"plan_cost"}) if _flag(case.args, "--planner") == "hold" else frozenset()
        bad = check_outputs(stdout, out_dir, json_stdout, extra)
        return ("NONFINITE", bad) if bad else ("OK", [])
    # rc != 0: judge the message
    reasons = []
    if not any(tok and tok in stderr for tok in case.expect):
        reasons.append("message names none of: " + ", ".join(sorted(set(t for t in case.expect if t)))[:200])
    if len(stderr) > 2000:
        reasons.append(f"message is {len(stderr)} characters")
    cl = cause_lines(stderr)
    c = Counter(cl)
    dups = [l for l, n in c.items() if n > 1]
    if dups:
        reasons.append("line printed twice: " + dups[0][:120])
    else:
        for i, a in enumerate(cl):
            for j, b in enumerate(cl):
                if i != j and len(a) >= 20 and a in b:
                    reasons.append("cause text repeated: " + a[:120])
                    break
            if len(reasons) and reasons[-1].startswith("cause text"):
                break
    return ("UNCLEAR", reasons) if reasons else ("OK", [])


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------
def generate(n: int, seed: int, tgen: TomlGen) -> list[Case]:
    cases = []
    n_paper = max(2, min(10, n // 40))
    paper_slots = set(random.Random(f"{seed}:paper").sample(range(n), min(n_paper, n)))
    for i in range(n):
        rng = random.Random(f"{seed}:{i}")
        if i in paper_slots:
            cases.append(tgen.make(rng, i, paper_ok=True))
            continue
        g = rng.choices(["toml", "scene", "csv", "flags"], [0.45, 0.2, 0.15, 0.2])[0]
        if g == "toml":
            cases.append(tgen.make(rng, i, paper_ok=False))
        elif g == "scene":
            cases.append(scene_case(rng, i))
        elif g == "csv":
            cases.append(csv_case(rng, i))
        else:
            cases.append(flags_case(rng, i))
    return cases


DEFAULT_LINES: set[str] = set()


def _norm(text: str) -> str:
    text = re.sub(r"`[^`]*`", "`_`", text)
    text = re.sub(r"'[^']*'", "'_'", text)
    text = re.sub(r"\[[^\]]*\]", "[_]", text)
    text = re.sub(r"thread 'main' \(\d+\)", "thread", text)
    text = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "N", text)
    return text.strip()


def signature(r: Result) -> str:
    """A rough root-cause key used to group non-OK cases."""
    c, sub = r.case, (r.case.args[0] if r.case.args else "-")
    if r.cls == "PANIC":
        m = re.search(r"panicked at [^\n]*\n([^\n]*)", r.stderr)
        return f"PANIC {sub}: " + _norm(m.group(1) if m else r.reasons[0])
    if r.cls == "HANG":
        keys = sorted(set(re.findall(r"(\w+\.\w+)(?:\[\d+\])? =", c.desc))) or [c.desc[:60]]
        return f"HANG {sub}: " + ",".join(keys)
    if r.cls == "NONFINITE":
        parts = set()
        for why in r.reasons:
            f = why.split(":")[0]
            m = re.search(r"(empty \w+|null at [\w.\[\]]+|JSON literal \w+|non-finite number at [\w.\[\]]+|"
                          r"\w+=[-+\w.]+|invalid JSON)", why)
            parts.add(f"{f} " + (_norm(m.group(1)) if m else "NaN/inf text"))
        return f"NONFINITE {sub}: " + "; ".join(sorted(parts))[:160]
    if r.cls == "UNCLEAR":
        kinds = sorted({"unnamed" if w.startswith("message names") else "long" if w.startswith("message is")
                        else "pipe" if w.startswith("not quiet") else "repeated" for w in r.reasons})
        lines = [l.strip() for l in r.stderr.strip().splitlines() if l.strip()]
        last = lines[-1] if lines else ""
        if last.startswith("For more information"):
            last = lines[0]
        return f"UNCLEAR {sub} [{'+'.join(kinds)}]: " + _norm(re.sub(r"^\d+:\s*", "", last))[:140]
    return "OK"


def describe(r: Result, binary: str) -> dict:
    c = r.case
    inp = ""
    changed = None
    if c.main_file and c.main_file in c.files:
        inp = c.files[c.main_file].decode("utf-8", "backslashreplace")
        if c.gen == "toml":
            changed = [l for l in inp.splitlines() if l.strip() and l not in DEFAULT_LINES]
    return {
        "case": c.idx, "generator": c.gen, "class": r.cls, "signature": signature(r), "reasons": r.reasons, "mutation": c.desc,
        "command": c.command_text(binary), "input_file": c.main_file, "input": inp[:300],
        "input_truncated": len(inp) > 300, "changed_lines": changed,
        "input_full": inp if len(inp) <= 20000 else None, "exit_code": r.rc, "stderr": r.stderr[:300],
        "seconds": round(r.seconds, 2),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--binary", default=str(HERE.parent / "target" / "release" / "occtrack"))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--failures", default="fuzz-failures.json")
    ap.add_argument("--only", default="", help="comma-separated case indices to (re)run")
    ap.add_argument("--keep", action="store_true", help="keep the per-case temp dirs")
    ap.add_argument("--max-wall", type=float, default=0, help="stop starting new cases after this many seconds")
    ap.add_argument("--list", action="store_true", help="print the generated cases and exit")
    ap.add_argument("--quiet", action="store_true", help="no per-case progress lines")
    a = ap.parse_args()
    binary = os.path.abspath(a.binary)

    env = dict(os.environ, RUST_BACKTRACE="0")
    defaults = subprocess.run([binary, "defaults"], capture_output=True, text=True, env=env, check=True).stdout
    tgen = TomlGen(defaults)
    DEFAULT_LINES.update(tgen.doc.render().splitlines())
    cases = generate(a.cases, a.seed, tgen)
    if a.only:
        keep_ids = {int(x) for x in a.only.split(",")}
        cases = [c for c in cases if c.idx in keep_ids]

    if a.list:
        for c in cases:
            print(f"#{c.idx:<4d} {c.gen:6s} {c.command_text(binary)}   # {c.desc[:150]}")
        return

    t_start = time.monotonic()
    results: list[Result] = []
    lock = threading.Lock()

    def task(c: Case):
        if a.max_wall and time.monotonic() - t_start > a.max_wall:
            return None
        r = run_case(c, binary, a.keep)
        with lock:
            results.append(r)
            if not a.quiet:
                print(f"[{len(results):4d}/{len(cases)}] #{c.idx:<4d} {c.gen:6s} {r.cls:9s} rc={r.rc} "
                      f"{r.seconds:6.2f}s {c.desc[:90]}" + (f"  dir={r.workdir}" if a.keep else ""),
                      flush=True)
        return r

    with cf.ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        list(ex.map(task, cases))
    results.sort(key=lambda r: r.case.idx)
    wall = time.monotonic() - t_start

    gens = ["toml", "scene", "csv", "flags"]
    table = defaultdict(Counter)
    for r in results:
        table[r.case.gen][r.cls] += 1
    print(f"\n=== summary: {len(results)} cases in {wall:.0f} s (seed {a.seed}) ===")
    print(f"{'generator':10s}" + "".join(f"{c:>10s}" for c in CLASSES) + f"{'total':>8s}")
    for g in gens + ["all"]:
        row = table[g] if g != "all" else sum(table.values(), Counter())
        print(f"{g:10s}" + "".join(f"{row[c]:10d}" for c in CLASSES) + f"{sum(row.values()):8d}")

    failures = [describe(r, binary) for r in results if r.cls != "OK"]
    print(f"\n=== {len(failures)} non-OK cases ===")
    for f in failures:
        print(f"\n--- #{f['case']} {f['generator']} {f['class']}: {'; '.join(f['reasons'])[:300]}")
        print(f"mutation: {f['mutation'][:300]}")
        print(f"command:  {f['command']}")
        if f["input_file"]:
            if f["changed_lines"] is not None:
                print("changed lines vs defaults: " + " | ".join(f["changed_lines"])[:300])
            print(f"{f['input_file']} (first 300 chars):\n{f['input']}" + (" [...]" if f["input_truncated"] else ""))
        print(f"exit: {f['exit_code']}   stderr: {f['stderr']!r}")
    groups = defaultdict(list)
    for f in failures:
        groups[f["signature"]].append(f["case"])
    print(f"\n=== {len(groups)} distinct failure signatures (rough root-cause grouping) ===")
    for sig, ids in sorted(groups.items(), key=lambda kv: (kv[0].split()[0], -len(kv[1]))):
        print(f"{len(ids):4d}x  {sig}   e.g. #{ids[0]}" + (f", #{ids[1]}" if len(ids) > 1 else ""))
    with open(a.failures, "w") as fh:
        json.dump({"seed": a.seed, "cases": len(results), "wall_s": round(wall, 1),
                   "summary": {g: dict(table[g]) for g in gens},
                   "signatures": {k: v for k, v in groups.items()}, "failures": failures}, fh, indent=2)
    print(f"\nfailures written to {a.failures}")


if __name__ == "__main__":
    main()
