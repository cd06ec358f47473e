"""The LLM layers: transports (pipeline.llm) import no role, reasoner, planner or sub-goal; roles
(pipeline.roles) import no reasoner, planner or sub-goal; the registry still offers the rule-based reasoner."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

from repo_paths import REPO_ROOT

PIPELINE = REPO_ROOT / "pipeline"

TRANSPORTS = ("pipeline.llm", "pipeline.llm.base", "pipeline.llm.openai_compat", "pipeline.llm.gemini",
              "pipeline.llm.gguf", "pipeline.llm.replay", "pipeline.llm.guard")


def _under(name: str, packages: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


def _imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import statement in ``path``, at any depth; a relative
    import is resolved against the file's package, and ``from pkg import name`` also yields ``pkg.name``."""
    rel = path.relative_to(PIPELINE.parent).with_suffix("")
    package = list(rel.parts[:-1])  # a module's package; for __init__.py, the package itself
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            out.append((node.lineno, module))
            out += [(node.lineno, f"{module}.{a.name}") for a in node.names]
    return out


def _violations(package_dir: Path, forbidden: tuple[str, ...]) -> list[str]:
    return [f"{f.relative_to(PIPELINE.parent)}:{line}: imports {name}"
            for f in sorted(package_dir.rglob("*.py")) for line, name in _imported_modules(f)
            if _under(name, forbidden)]


def test_transports_load_no_role_reasoner_planner_or_subgoal():
    code = (f"import json, sys\nimport {', '.join(TRANSPORTS)}\n"
            "print(json.dumps(sorted(m for m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    above = ("pipeline.roles", "pipeline.reasoner", "pipeline.subgoal", "pipeline.planner")
    assert [m for m in loaded if _under(m, above)] == []


def test_llm_imports_nothing_above_it():
    forbidden = ("pipeline.roles", "pipeline.reasoner", "pipeline.subgoal", "pipeline.planner", "pipeline.prior")
    assert _violations(PIPELINE / "llm", forbidden) == []


def test_roles_import_no_reasoner_planner_or_subgoal():
    assert _violations(PIPELINE / "roles", ("pipeline.reasoner", "pipeline.planner", "pipeline.subgoal")) == []


def test_static_check_sees_relative_and_nested_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "pipeline" / "llm"
    pkg.mkdir(parents=True)
    (pkg / "x.py").write_text("from .. import roles\n\ndef f():\n    import pipeline.planner.grid\n")
    monkeypatch.setattr(sys.modules[__name__], "PIPELINE", tmp_path / "pipeline")
    assert len(_violations(pkg, ("pipeline.roles", "pipeline.planner"))) == 2


def test_registry_still_offers_the_rule_reasoner():
    from pipeline.llm import make_backend
    from pipeline.reasoner.rule import RuleReasoner

    assert type(make_backend("rule")) is RuleReasoner
