"""The package's import graph, read from the source (every import, at module level or inside a
function, as the issue that asked for it counts them): no module reaches itself back through
others."""

import ast
import re
from pathlib import Path

import flexsim

PACKAGE = Path(flexsim.__file__).parent


def _modules():
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def import_graph():
    """module → the flexsim modules it imports (a name imported from a package counts as its
    submodule when there is one)."""
    mods = _modules()
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    graph[name].add(sub if sub in mods else target)
            elif isinstance(node, ast.Import):
                graph[name].update(alias.name for alias in node.names)
        graph[name] = {t for t in graph[name] if t in mods and t != name}
    return graph


def circles(graph):
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, found, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
    return found


def test_the_graph_reader_finds_a_circle_where_there_is_one():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_the_graph_reads_relative_imports_and_function_level_ones():
    graph = import_graph()
    assert "flexsim.errors" in graph["flexsim.model.spec"]                       # from .errors import …
    assert "flexsim.sim._lockstep_batch" in graph["flexsim.sim.lockstep"]
    assert "flexsim.synthesis.lmi" in graph["flexsim.synthesis"]           # a package's own __init__
    assert "flexsim.model.spec" in graph["flexsim.evaluation.cases"]              # an import inside a function


def test_no_import_circle():
    assert circles(import_graph()) == []


#: The package's wings, bottom to top (docs/architecture.md): a module imports only from its own
#: wing and the wings below it. A module is in the wing of the longest prefix that names it.
WINGS = (
    ("base", ("flexsim.errors", "flexsim.atomic", "flexsim.strict_json", "flexsim.formatting", "flexsim.resources",
              "flexsim.tustin", "flexsim._version")),
    ("registries", ("flexsim.methods", "flexsim.motion_kinds")),
    ("synthesis", ("flexsim.synthesis",)),
    ("model", ("flexsim.model",)),
    ("linear", ("flexsim.linear",)),
    ("sim", ("flexsim.sim",)),
    ("io", ("flexsim.io",)),
    ("design", ("flexsim.design",)),
    ("motion", ("flexsim.motion",)),
    ("identify", ("flexsim.identify",)),
    ("apps", ("flexsim.evaluation", "flexsim.paper")),
    ("envs", ("flexsim.envs",)),
    ("front", ("flexsim.cli", "flexsim")),
)


def wing_of(module):
    """The index of the module's wing in :data:`WINGS` (None: in none)."""
    best = None
    for i, (_, prefixes) in enumerate(WINGS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[1]):
                best = (i, len(p))
    return None if best is None else best[0]


def upward_imports(graph):
    """(module, its wing, imported module, its wing) for every import that runs back up."""
    return sorted((m, WINGS[wing_of(m)][0], t, WINGS[wing_of(t)][0]) for m, ts in graph.items() for t in ts
                  if wing_of(m) is not None and wing_of(t) is not None and wing_of(t) > wing_of(m))


def test_every_module_has_a_wing_and_no_import_runs_back_up():
    """Every module of the package is in one wing, and none imports from a wing above its own (at
    module level or inside a function)."""
    graph = import_graph()
    assert [m for m in graph if wing_of(m) is None] == []
    assert upward_imports(graph) == []


def test_the_layering_check_sees_an_upward_import():
    """The check itself: a wing below importing one above is named (e.g. the spec importing the
    engine), and a wing importing its own or one below is not."""
    graph = {"flexsim.model.spec": {"flexsim.sim.mujoco_loop", "flexsim.errors"}, "flexsim.sim.mujoco_loop": {"flexsim.model.spec"},
             "flexsim.errors": set()}
    assert upward_imports(graph) == [("flexsim.model.spec", "model", "flexsim.sim.mujoco_loop", "sim")]
    assert wing_of("flexsim.synthesis.structured") == 2 and wing_of("flexsim.cli.run") == len(WINGS) - 1
    assert wing_of("flexsim") == len(WINGS) - 1 and wing_of("somewhere.else") is None


def test_the_docs_list_the_wings_in_order():
    """docs/architecture.md's wing list is the test's, in the same order."""
    text = (PACKAGE.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    listed = [line.split("**")[1] for line in text.splitlines() if re.match(r"\d+\. \*\*", line)]
    assert listed == [name for name, _ in WINGS]
