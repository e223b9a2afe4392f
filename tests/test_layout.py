"""The architecture, checked: layers import only downwards, no import cycles, no module over 600
lines, and the grid / continuous decision taken in the worlds only."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "riskrl"

# Lowest first. A module may import its own layer and the layers below it, never above.
LAYERS = ["base", "envs", "algorithms", "exact", "worlds", "io", "report", "gym", "pipelines", "cli"]


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        out[name] = path
    return out


def _imports(path: Path) -> set[str]:
    """riskrl modules imported anywhere in the file (top level or inside functions)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("riskrl")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("riskrl"):
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) >= 2 and parts[1].startswith("cli_"):
        return LAYERS.index("cli")  # a command's options beside cli.py (riskrl/cli_certify.py)
    if len(parts) < 2 or parts[1] not in LAYERS:
        return None  # riskrl itself, riskrl.__main__
    return LAYERS.index(parts[1])


MODULES = _modules()


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_go_down(module):
    mine = _layer(module)
    if mine is None:
        return
    for target in _imports(MODULES[module]):
        theirs = _layer(target)
        if theirs is not None:
            assert theirs <= mine, f"{module} (layer {LAYERS[mine]}) imports {target} ({LAYERS[theirs]})"


def test_no_import_cycles():
    graph = {m: {t for t in _imports(p) if t in MODULES and t != m} for m, p in MODULES.items()}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(t) :], t]))
            if t not in state:
                visit(t, [*stack, t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_over_600_lines(module):
    n = len(MODULES[module].read_text().splitlines())
    assert n <= 600, f"{module}: {n} lines"


# Modules that may import riskrl.gym inside a function (never at the top): the import runs only
# for a gym: target (certify) or an external benchmark method's envs, so the core install works
# without gymnasium (tested in test_certify.py).
DEFERRED_GYM = {"riskrl.pipelines.certify_targets", "riskrl.pipelines.benchmark_external"}


def _top_level_nodes(tree: ast.AST) -> list[ast.AST]:
    """The nodes of a module outside any function body."""
    out, todo = [], [tree]
    while todo:
        node = todo.pop()
        out.append(node)
        todo += [
            c for c in ast.iter_child_nodes(node) if not isinstance(c, ast.FunctionDef | ast.AsyncFunctionDef)
        ]
    return out


def test_only_riskrl_gym_imports_gymnasium():
    """gymnasium is the optional extra riskrl[gym]: the core install must work without it."""
    offenders = []
    for module, path in MODULES.items():
        if module == "riskrl.gym" or module.startswith("riskrl.gym."):
            continue
        tree = ast.parse(path.read_text())
        for node in _top_level_nodes(tree) if module in DEFERRED_GYM else ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{module}: {n}" for n in names if n.split(".")[0] in ("gymnasium", "gym")]
            offenders += [f"{module}: {n}" for n in names if n == "riskrl.gym" or n.startswith("riskrl.gym.")]
    assert not offenders, offenders


# A branch on the world's type: env.type compared, the world's name compared, an is_grid flag.
BRANCH = re.compile(
    r"env\.type\s*[=!]=|\.name\s*[=!]=\s*[\"'](grid|continuous|finite|racetrack)|is_grid|is_continuous|is_finite_world"
)


def test_grid_or_continuous_is_decided_in_the_worlds_only():
    """Outside riskrl/worlds/ only config validation (base/config.py) may branch on the type."""
    offenders = []
    for module, path in MODULES.items():
        if module.startswith(("riskrl.worlds", "riskrl.base.config")):
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if BRANCH.search(line):
                offenders.append(f"{module}:{i}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


def test_the_branch_pattern_catches_a_branch():
    """The pattern above is not vacuous."""
    assert BRANCH.search('if exp.env.type == "grid":')
    assert BRANCH.search("kind = 1 if data.is_grid else 2")
    assert BRANCH.search('if world.name == "racetrack":')
    assert not BRANCH.search("world = world_of(exp)")


def test_benchmark_sections_import():
    """`make bench` is not run in CI: its modules must at least import against the current API."""
    import importlib

    from benchmarks.run import SECTIONS

    for name in SECTIONS:
        importlib.import_module(name)


def _method_literal_uses(source: str, names: tuple[str, ...]) -> list[int]:
    """Lines where a multiplier method's name is dispatched on as a string literal: compared
    (``==``, ``!=``, ``in`` a literal tuple / list / set), matched (``case "dual":``), used as a
    dict key, or bound to a constant (``DUAL = "dual"``, then compared)."""

    def named(node: ast.AST | None) -> bool:
        if isinstance(node, ast.Constant):
            return node.value in names
        if isinstance(node, ast.Tuple | ast.List | ast.Set):
            return any(named(e) for e in node.elts)
        return False

    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare) and any(named(n) for n in (node.left, *node.comparators)):
            lines.append(node.lineno)
        elif isinstance(node, ast.MatchValue) and named(node.value):
            lines.append(node.lineno)
        elif isinstance(node, ast.Dict) and any(named(k) for k in node.keys):
            lines.append(node.lineno)
        elif isinstance(node, ast.Assign | ast.AnnAssign) and isinstance(node.value, ast.Constant):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if named(node.value) and all(isinstance(t, ast.Name) and t.id.isupper() for t in targets):
                lines.append(node.lineno)
    return sorted(set(lines))


REGISTRY = "riskrl.base.multiplier_methods"


def test_multiplier_methods_are_dispatched_through_the_registry_only():
    """No module but the registry compares a multiplier method's name as a string literal:
    a method's behaviour is asked of its ``MultiplierMethod`` entry."""
    from riskrl.base.multiplier_methods import NAMES

    offenders = []
    for module, path in MODULES.items():
        if module == REGISTRY:
            continue
        text = path.read_text()
        for i in _method_literal_uses(text, NAMES):
            offenders.append(f"{module}:{i}: {text.splitlines()[i - 1].strip()}")
    assert not offenders, "\n".join(offenders)


def test_the_method_literal_check_catches_a_comparison():
    """The check above is not vacuous: each way of dispatching on a literal name is caught (the
    code this registry replaced among them), and asking the registry is not."""
    names = ("dual", "pid")
    caught = [
        'gains = f"lr" if con.method == "dual" else "kp"',
        'if spec.method != "pid":\n    raise ValueError',
        'ok = method in ("fixed-eta", "dual")',
        'match method:\n    case "pid":\n        pass',
        'ONLINE = {"dual": ("dual", "dual-mix")}',
        'DUAL = "dual"',
    ]
    for source in caught:
        assert _method_literal_uses(source, names), source
    for source in [
        "gains = method_of(con.method).gains_text(con)",
        'text = "dual ascent and the PID Lagrangian"',
        'ok = method == "fixed-eta"',
    ]:
        assert not _method_literal_uses(source, names), source
    assert (ROOT / "base" / "multiplier_methods.py").exists()  # the exemption names a real module


def test_the_deferred_gym_exemption_still_catches_a_top_level_import():
    """DEFERRED_GYM modules are exempt only for imports inside functions."""

    def imported(source: str) -> list[str]:
        nodes = _top_level_nodes(ast.parse(source))
        return [a.name for n in nodes if isinstance(n, ast.Import) for a in n.names]

    assert imported("import riskrl.gym.episodes") == ["riskrl.gym.episodes"]
    assert imported("try:\n    import gymnasium\nexcept ImportError:\n    pass") == ["gymnasium"]
    assert imported("def f():\n    import riskrl.gym.episodes") == []
    assert DEFERRED_GYM <= set(MODULES)


# --------------------------------------------------------------------------------------------
# One place for file names (issue 18): every name riskrl writes is a constant of base.files.

FILES_MODULE = "riskrl.base.files"
_FILE_NAME = re.compile(r"^[A-Za-z0-9_\-]+\.(csv|npz|npy|json|md|png|svg|yaml)$")


def _file_name_literals(source: str) -> list[int]:
    """Lines where a bare output file name (``"risk.csv"``) is spelled as a string literal, in
    code or inside an f-string; docstrings, and paths with a directory part, are not counted."""
    tree = ast.parse(source)
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            if _FILE_NAME.match(node.value.strip()):
                lines.append(node.lineno)
    return sorted(set(lines))


def test_file_names_live_in_base_files_only():
    """No module but ``base.files`` spells the name of a file riskrl writes: a writer and every
    reader import the one constant (messages name files through it or in prose)."""
    offenders = []
    for module, path in MODULES.items():
        if module == FILES_MODULE:
            continue
        text = path.read_text()
        for i in _file_name_literals(text):
            offenders.append(f"{module}:{i}: {text.splitlines()[i - 1].strip()}")
    assert not offenders, "\n".join(offenders)


def test_the_file_name_check_catches_a_literal():
    """The check above is not vacuous: a constant, a path join and an f-string part are caught;
    a docstring, a suffix test and a path with a directory are not."""
    for source in ['RISK_CSV = "risk.csv"', 'p = run / "q.npz"', 'x = tables["breakpoints.csv"]']:
        assert _file_name_literals(source), source
    for source in [
        '"""Writes risk.csv."""',
        'ok = path.suffix == ".csv"',
        'EXPERIMENTS = ["experiments/paper-grid.yaml"]',
        "from riskrl.base.files import RISK_CSV",
    ]:
        assert not _file_name_literals(source), source
    assert (ROOT / "base" / "files.py").exists()


# --------------------------------------------------------------------------------------------
# The benchmark's methods and a sweep cell's commands are dispatched through their registries.

BENCHMARK_REGISTRY = "riskrl.pipelines.benchmark_methods"
SWEEP_REGISTRY = "riskrl.pipelines.sweep_commands"


def _constant_pairs(source: str, names: tuple[str, ...]) -> list[int]:
    """Lines of ``A, B = "x", "y"``: upper-case names bound to literal names in one tuple
    assignment (how ``pipelines.benchmark`` named its methods before the registry)."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Tuple):
            targets = [t for tgt in node.targets for t in getattr(tgt, "elts", [tgt])]
            values = {v.value for v in node.value.elts if isinstance(v, ast.Constant)}
            if all(isinstance(t, ast.Name) and t.id.isupper() for t in targets) and values & set(names):
                lines.append(node.lineno)
    return lines


def _registry_literal_uses(source: str, names: tuple[str, ...]) -> list[int]:
    """``_method_literal_uses`` and ``_constant_pairs``: every way of dispatching on a name."""
    return sorted(set(_method_literal_uses(source, names)) | set(_constant_pairs(source, names)))


def _literal_offenders(names: tuple[str, ...], exempt: set[str]) -> list[str]:
    offenders = []
    for module, path in MODULES.items():
        if module in exempt:
            continue
        text = path.read_text()
        for i in _registry_literal_uses(text, names):
            offenders.append(f"{module}:{i}: {text.splitlines()[i - 1].strip()}")
    return offenders


def test_benchmark_methods_are_dispatched_through_the_registry_only():
    """No module but the registry ``pipelines.benchmark_methods`` compares a benchmark method's
    name or one of its row names (``fixed-eta``, ``dual-mix``, ...) as a string literal (the
    online multipliers' own names are also the multiplier registry's, exempt as well)."""
    from riskrl.pipelines.benchmark_methods import METHODS

    names = tuple(dict.fromkeys(n for m in METHODS.values() for n in (m.name, *m.rows)))
    assert {"fixed-eta", "tune-eta", "tune-eta-mixture", "dual-mix"} <= set(names)
    offenders = _literal_offenders(names, {BENCHMARK_REGISTRY, REGISTRY})
    assert not offenders, "\n".join(offenders)


def test_sweep_cell_commands_are_dispatched_through_the_registry_only():
    """No module but ``pipelines.sweep_commands`` compares a sweep cell command's name (``run``,
    ``frontier``, ``tune-eta``) as a string literal: a command's behaviour is its ``CellCommand``
    (``tune-eta`` is also a benchmark method: its registry is exempt too)."""
    from riskrl.pipelines.sweep_commands import CELL_COMMANDS

    names = tuple(CELL_COMMANDS)
    assert set(names) == {"run", "frontier", "tune-eta"}
    offenders = _literal_offenders(names, {SWEEP_REGISTRY, BENCHMARK_REGISTRY})
    assert not offenders, "\n".join(offenders)


def test_the_registry_literal_checks_catch_the_dispatch_they_replaced():
    """The two checks above are not vacuous: the dispatch ``pipelines.benchmark`` did before its
    registry, and a sweep comparing its command, are caught; asking the registries is not."""
    bench = ("fixed-eta", "tune-eta", "tune-eta-mixture")
    for source in [
        'FIXED_ETA, TUNE_ETA, TUNE_ETA_MIXTURE = "fixed-eta", "tune-eta", "tune-eta-mixture"',
        'if method == FIXED_ETA or method == "fixed-eta":\n    pass',
        'results = tuned(world, suite, d, s, mixture=method == "tune-eta-mixture")',
    ]:
        assert _registry_literal_uses(source, bench), source
    commands = ("run", "frontier", "tune-eta")
    for source in ['if spec.command == "run":\n    pass', 'splits = task.command in ("run",)']:
        assert _registry_literal_uses(source, commands), source
    for source in [
        "outcomes = METHODS[method].outcomes(world, prepared, suite, d, s)",
        "CELL_COMMANDS[spec.command].run_cell(experiment, overrides, options, out)",
        '@app.command("tune-eta")\ndef tune_eta():\n    pass',
        'A, B = "fixed", "run-away"',
    ]:
        assert not _registry_literal_uses(source, (*bench, *commands)), source
    assert (ROOT / "pipelines" / "benchmark_methods.py").exists()
    assert (ROOT / "pipelines" / "sweep_commands.py").exists()


# --------------------------------------------------------------------------------------------
# The World interface and the learner / risk-method registries (issue 18, part 1)

MAX_WORLD_MEMBERS = 20


def _world_members() -> list[str]:
    from riskrl.worlds.base import World

    return sorted(m for m in dir(World) if not m.startswith("_"))


def test_the_world_interface_stays_small():
    """``World`` keeps what differs between worlds (model, policy, estimators, references):
    learning lives in ``worlds.training`` / ``worlds.learners``, risk estimation in
    ``worlds.risk``, foreign policies behind ``World.foreign``. The count is of the public
    methods and properties of the class (what ``dir`` lists: data attributes declared only by
    annotation, the labels and file names, are not counted)."""
    members = _world_members()
    assert len(members) <= MAX_WORLD_MEMBERS, f"{len(members)} public members: {members}"


def test_the_world_member_count_is_not_vacuous():
    """The count above sees methods, properties and class attributes with a value."""
    from riskrl.worlds.base import World

    class Bigger(World):
        extra_value = 1

        def extra_method(self):
            pass

        @property
        def extra_property(self):
            return 0

    seen = {m for m in dir(Bigger) if not m.startswith("_")} - set(_world_members())
    assert seen == {"extra_value", "extra_method", "extra_property"}


def test_the_learner_tables_name_the_same_learners():
    """``base.config.LEARNERS`` (what validation checks: worlds, action set, options) and
    ``worlds.learners.LEARNERS`` (kernels, text, policy form) are keyed by the same names, and
    every world registered in ``worlds.WORLDS`` has at least one learner."""
    from riskrl.base import config
    from riskrl.worlds import WORLDS
    from riskrl.worlds.learners import LEARNERS

    assert list(config.LEARNERS) == list(LEARNERS)
    assert set(config.ENV_TYPES) == set(WORLDS)
    for env_type in WORLDS:
        assert config.learners_of(env_type), env_type
    for rule in config.LEARNERS.values():
        assert set(rule.worlds) <= set(WORLDS)


# Each registry module may name its own entries; nothing else dispatches on them.
LEARNER_REGISTRIES = {"riskrl.worlds.learners", "riskrl.base.config"}
RISK_REGISTRY = "riskrl.worlds.risk"
RISK_OUTPUTS_REGISTRY = "riskrl.base.risk_methods"  # the registry's half below the estimators
# Modules whose literals "exact" / "mc" are not risk methods: worlds.base, ReferenceKind.EXACT's
# value (a label of the reference); pipelines.certify, its own estimator table (``--method
# mc|is``, a registry of certify's estimators).
RISK_LITERALS_PENDING = {"riskrl.worlds.base", "riskrl.pipelines.certify"}


def test_learners_are_dispatched_through_the_registry_only():
    """No module but the two learner tables compares a learner's name (``train.algorithm``) as a
    string literal: what differs between learners is asked of their registry entries."""
    from riskrl.worlds.learners import LEARNERS

    offenders = _literal_offenders(tuple(LEARNERS), LEARNER_REGISTRIES)
    assert not offenders, "\n".join(offenders)


def test_risk_methods_are_dispatched_through_the_registry_only():
    """No module but ``worlds.risk`` (and the listed ones still to move) compares a risk
    method's name (``estimate-risk --method``) as a string literal."""
    from riskrl.worlds.risk import NAMES

    offenders = _literal_offenders(NAMES, {RISK_REGISTRY, RISK_OUTPUTS_REGISTRY} | RISK_LITERALS_PENDING)
    assert not offenders, "\n".join(offenders)
    assert RISK_LITERALS_PENDING <= set(MODULES)  # the exemptions name real modules


def test_the_registry_checks_catch_what_they_replaced():
    """The code the registries replaced is caught by the literal check."""
    caught = [
        'actor_critic = self.train.algorithm == "actor_critic"',
        'LEARNER_KERNELS = {"sarsa": kernel}',
        'if "td" in methods and rk.episodes > 0:\n    pass',
        'METHOD_COLUMNS = {"td": ("p_fail_td",)}',
    ]
    for source in caught:
        assert _method_literal_uses(source, ("q_learning", "sarsa", "actor_critic", "td", "mc", "exact")), (
            source
        )


def test_the_two_halves_of_the_risk_registry_name_the_same_methods():
    """``base.risk_methods.RISK_OUTPUTS`` (columns, settings, trace file: what io and the
    results classes read) and ``worlds.risk.RISK_METHODS`` (the estimators) list the same
    methods in the same order, and risk_summary.csv's columns come from the first."""
    from riskrl.base.risk_methods import RISK_OUTPUTS
    from riskrl.worlds import METHOD_COLUMNS, METHOD_SETTINGS
    from riskrl.worlds.risk import RISK_METHODS

    assert list(RISK_OUTPUTS) == list(RISK_METHODS)
    assert METHOD_COLUMNS == {n: o.columns for n, o in RISK_OUTPUTS.items()}
    assert METHOD_SETTINGS == {n: o.settings for n, o in RISK_OUTPUTS.items()}
