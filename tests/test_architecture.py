"""The structure docs/architecture.md promises, checked on the Rust sources.

- No import cycle among the core's modules (each can be read, and changed, before the ones that
  use it).
- Every numerical threshold is a constant of ``rust/tolerances.rs``: no other module defines a
  floating-point tolerance constant.
- Every ``unsafe fn`` states its contract in a ``# Safety`` section.
"""

from __future__ import annotations

import re
from pathlib import Path

RUST = Path(__file__).resolve().parent.parent / "rust"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(RUST).with_suffix("").parts)
    if parts[-1] in ("mod", "lib"):
        parts = parts[:-1]
    return "::".join(parts) or "crate"


def _without_tests_and_comments(source: str) -> str:
    """The source less ``#[cfg(test)] mod … { … }`` blocks and ``//`` comments."""
    source = re.sub(r"//[^\n]*", "", source)
    while True:
        m = re.search(r"#\[cfg\(test\)\]\s*(?:pub(?:\([a-z]+\))?\s+)?mod\s+\w+\s*\{", source)
        if not m:
            return source
        depth, j = 1, m.end()
        while depth and j < len(source):
            depth += {"{": 1, "}": -1}.get(source[j], 0)
            j += 1
        source = source[:m.start()] + source[j:]


def _imports() -> dict[str, set[str]]:
    """Module → the modules of the crate it names (``crate::…`` and ``super::…`` paths)."""
    files = {_module_name(p): p for p in RUST.rglob("*.rs")}
    names = set(files)
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        source = _without_tests_and_comments(path.read_text(encoding="utf-8"))
        parent = name.rsplit("::", 1)[0] if "::" in name else ""
        refs: set[str] = set()
        for m in re.finditer(r"\b(crate|super)((?:::\w+)+)(?:::\{([^}]*)\})?", source):
            base = [] if m.group(1) == "crate" else ([parent] if parent else [])
            segments = base + m.group(2).strip(":").split("::")
            for k in range(len(segments), 0, -1):
                if "::".join(segments[:k]) in names:
                    refs.add("::".join(segments[:k]))
                    break
            for item in (m.group(3) or "").split(","):
                candidate = "::".join(segments + [item.strip().split("::")[0]])
                if candidate in names:
                    refs.add(candidate)
        refs.discard(name)
        graph[name] = refs
    return graph


def test_the_rust_modules_have_no_import_cycle():
    graph = _imports()
    # The parser found the modules and their imports at all.
    assert {"solve::batched", "solve::compliance", "solve::writeback", "mount", "tolerances"} <= set(graph)
    assert "solve::compliance" in graph["solve::batched"]
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_tolerances_live_in_one_module():
    pattern = re.compile(r"\bconst\s+[A-Z_0-9]+\s*:\s*f64\s*=\s*[0-9.]+e-?[0-9]+")
    found = [f"{p.relative_to(RUST)}: {m.group(0)}"
             for p in RUST.rglob("*.rs") if p.name != "tolerances.rs"
             for m in pattern.finditer(_without_tests_and_comments(p.read_text(encoding="utf-8")))]
    assert not found, "thresholds outside rust/tolerances.rs: " + "; ".join(found)
    # The module itself holds the ones the routes use.
    text = (RUST / "tolerances.rs").read_text(encoding="utf-8")
    for name in ("NEAR_RESONANCE", "COMPLIANCE_GROWTH_LIMIT", "DENSE_MAX_MULTIPLIER", "RELATIVE_PIVOT_TOLERANCE"):
        assert f"pub const {name}" in text


def test_every_unsafe_fn_states_its_safety_contract():
    missing = []
    for path in RUST.rglob("*.rs"):
        lines = path.read_text(encoding="utf-8").splitlines()
        for i, line in enumerate(lines):
            if re.search(r"\bunsafe fn\b", line) and not line.lstrip().startswith("//"):
                doc = []
                j = i - 1
                while j >= 0 and (lines[j].lstrip().startswith(("///", "#[")) or not lines[j].strip()):
                    doc.append(lines[j])
                    j -= 1
                # A target-feature wrapper made by a macro states its contract at the call.
                if not any("# Safety" in d for d in doc) and "macro_rules" not in "".join(lines[max(0, i - 12):i]):
                    missing.append(f"{path.relative_to(RUST)}:{i + 1}")
    assert not missing, "unsafe fn without a # Safety section: " + ", ".join(missing)
