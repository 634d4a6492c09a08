#!/usr/bin/env python3
"""Import cycles between a crate's files (issue 31): fails when two files of one crate reach
each other through `use` paths or inline `crate::`/`super::` paths.

A file is its module (`src/a/b.rs` and `src/a/b/mod.rs` are `a::b`; `#[path]` is followed). A
path names the deepest module file it reaches (`crate::a::b::Item` names `a::b` if that file
exists, else `a`). A parent and its own submodules do not count (a parent declaring its child
and the child using `super::` is not a cycle). Test code is left out (`#[cfg(test)]` modules,
inline or in files: a test may build anything). Comments, strings and char literals are left
out before the paths are read.

Usage: import_cycles.py [workspace root]   (prints each cycle; exit 1 if there is one)
"""

import re
import sys
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python < 3.11: the two keys read here, by pattern
    tomllib = None


def toml_members(text: str) -> list[str]:
    if tomllib is not None:
        return tomllib.loads(text)["workspace"]["members"]
    block = re.search(r"^members\s*=\s*\[([^\]]*)\]", text, re.M)
    return re.findall(r'"([^"]+)"', block.group(1)) if block else []


def toml_package_name(text: str) -> str:
    if tomllib is not None:
        return tomllib.loads(text)["package"]["name"]
    return re.search(r'^name\s*=\s*"([^"]+)"', text, re.M).group(1)

IDENT = r"[A-Za-z_][A-Za-z0-9_]*"


RAW_STRING = re.compile(r'r(#*)"')
# A char literal (not a lifetime): one char, an escape, or a \x / \u{…} escape.
CHAR_LITERAL = re.compile(r"'(\\x[0-9a-fA-F]{2}|\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'")


def strip_code(text: str) -> str:
    """The source without comments, string and char literals (newlines kept)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    out.append("\n" if text[i] == "\n" else "")
                    i += 1
        elif c == "r" and (raw := RAW_STRING.match(text, i)) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            hashes = raw.group(1)
            end = text.find('"' + hashes, raw.end())
            end = n if end < 0 else end + 1 + len(hashes)
            out.append("\n" * text.count("\n", i, end))
            i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append("\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'" and (char := CHAR_LITERAL.match(text, i)):
            i = char.end()
        else:
            out.append(c)
            i += 1
    return "".join(out)


def without_test_modules(text: str) -> str:
    """The code without its inline `#[cfg(test)] mod name { ... }` blocks."""
    pattern = re.compile(r"#\[cfg\(test\)\]\s*(?:#\[[^\]]*\]\s*)*(?:pub(?:\([^)]*\))?\s+)?mod\s+" + IDENT + r"\s*\{")
    while (m := pattern.search(text)) is not None:
        depth, k = 1, m.end()
        while k < len(text) and depth:
            depth += {"{": 1, "}": -1}.get(text[k], 0)
            k += 1
        text = text[: m.start()] + "\n" * text.count("\n", m.start(), k) + text[k:]
    return text


def expand_use(tree: str) -> list[str]:
    """`a::{b, c::{d, e}}` → ["a::b", "a::c::d", "a::c::e"]."""
    tree = re.sub(r"\s+", "", tree)
    depth, start, parts = 0, 0, []
    # split on top-level commas
    for k, ch in enumerate(tree):
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(tree[start:k])
            start = k + 1
    parts.append(tree[start:])
    paths = []
    for part in filter(None, parts):
        brace = part.find("{")
        if brace < 0:
            paths.append(part.split(" as ")[0])
            continue
        prefix, inner = part[:brace], part[brace + 1 : part.rfind("}")]
        for sub in expand_use(inner):
            paths.append(prefix + sub if sub != "self" else prefix.rstrip(":"))
    return paths


class Crate:
    def __init__(self, name: str, src: Path):
        self.name, self.src, self.files = name, src, {}  # module path (tuple) -> file
        roots = [p for p in (src / "lib.rs", src / "main.rs") if p.exists()]
        for root in roots:
            self.walk(root, ())

    def walk(self, file: Path, module: tuple):
        if module in self.files:
            return
        self.files[module] = file
        text = strip_code(file.read_text(encoding="utf-8"))
        # Submodule files live beside a root or mod.rs file, else in a folder named after it.
        here = file.parent if file.name in ("lib.rs", "main.rs", "mod.rs") else file.parent / file.stem
        for m in re.finditer(r"((?:#\[[^\]]*\]\s*)*)(?:pub(?:\([^)]*\))?\s+)?mod\s+(" + IDENT + r")\s*;", text):
            attrs, name = m.group(1), m.group(2)
            if re.search(r"#\[cfg\(test\)\]", attrs or ""):
                continue
            path_attr = re.search(r'#\[path\s*=\s*"([^"]+)"\]', attrs or "")
            if path_attr:
                target = file.parent / path_attr.group(1)
            else:
                target = next((p for p in (here / f"{name}.rs", here / name / "mod.rs") if p.exists()), None)
            if target is not None and target.exists():
                self.walk(target, module + (name,))

    def resolve(self, module: tuple, path: str) -> tuple | None:
        """The module file a path in `module` names (None: outside the crate)."""
        parts = path.split("::")
        if parts[0] == "crate":
            base, rest = (), parts[1:]
        elif parts[0] in ("super", "self"):
            base = module
            while parts and parts[0] in ("super", "self"):
                if parts[0] == "super":
                    base = base[:-1]
                parts = parts[1:]
            rest = parts
        else:
            return None
        target = base
        for p in rest:
            if target + (p,) in self.files:
                target = target + (p,)
            else:
                break
        return target

    def edges(self) -> dict[tuple, set[tuple]]:
        graph = {m: set() for m in self.files}
        path_re = re.compile(r"(?<![A-Za-z0-9_:])((?:crate|super|self)(?:::(?:" + IDENT + r"|\*))+)")
        for module, file in self.files.items():
            text = without_test_modules(strip_code(file.read_text(encoding="utf-8")))
            paths = []
            for u in re.finditer(r"\buse\s+([^;]+);", text):
                paths += expand_use(u.group(1))
            paths += [m.group(1) for m in path_re.finditer(re.sub(r"\buse\s+[^;]+;", "", text))]
            for path in paths:
                target = self.resolve(module, path.rstrip(":*").rstrip(":"))
                if target is None or target == module:
                    continue
                # A module and its own submodules are one unit.
                if target[: len(module)] == module or module[: len(target)] == target:
                    continue
                graph[module].add(target)
        return graph


def cycles(graph: dict) -> list[list]:
    """Strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def self_test() -> int:
    """The check finds a cycle it must, and none where there is none."""
    import tempfile

    files = {
        "Cargo.toml": '[workspace]\nmembers = ["a"]\n',
        "a/Cargo.toml": '[package]\nname = "a"\n',
        "a/src/lib.rs": "pub mod x;\npub mod y;\npub mod p;\n#[cfg(test)]\nmod t;\n",
        # x <-> y through a grouped use and an inline path.
        "a/src/x.rs": "use crate::{y::{Y as Why}, p};\npub struct X;\n",
        "a/src/y.rs": "pub struct Y;\nfn f() -> crate::x::X { crate::x::X }\n// crate::p::Q in a comment\n",
        # A parent and its child: not a cycle; a test module: left out.
        "a/src/p.rs": "mod c;\npub use c::Q;\n#[cfg(test)]\nmod tests { use crate::x::X; }\n",
        "a/src/p/c.rs": 'use super::super::y::Y;\npub struct Q;\nconst S: &str = "crate::x::X";\n',
        "a/src/t.rs": "use crate::y::Y;\n",
    }
    with tempfile.TemporaryDirectory() as d:
        for name, text in files.items():
            (Path(d) / name).parent.mkdir(parents=True, exist_ok=True)
            (Path(d) / name).write_text(text)
        crate = Crate("a", Path(d) / "a" / "src")
        found = cycles(crate.edges())
        want = [[("x",), ("y",)]]
        if found != want or ("t",) in crate.files:
            print(f"self-test: found {found}, want {want}: the check is broken", file=sys.stderr)
            return 1
    return 0


def main() -> int:
    if self_test() != 0:
        return 1
    root = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    members = toml_members((root / "Cargo.toml").read_text())
    found, crates = 0, 0
    for pattern in members:
        for dir in sorted(root.glob(pattern)):
            manifest = dir / "Cargo.toml"
            if not manifest.exists() or not (dir / "src").is_dir():
                continue
            name = toml_package_name(manifest.read_text())
            crate = Crate(name, dir / "src")
            if not crate.files:
                print(f"{name}: no lib.rs or main.rs under {dir / 'src'}: the check is broken", file=sys.stderr)
                return 1
            crates += 1
            for component in cycles(crate.edges()):
                found += 1
                names = " <-> ".join(str(crate.files[m].relative_to(root)) for m in component)
                print(f"import cycle in {name}: {names}", file=sys.stderr)
    if crates == 0:
        print("no workspace crate found: the check is broken", file=sys.stderr)
        return 1
    if found:
        print(f"{found} import cycle(s) between files: break each (move the shared item down, or invert the call)", file=sys.stderr)
        return 1
    print(f"no import cycles between files ({crates} crates)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
