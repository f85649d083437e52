"""Every code reference in docs/ and the README resolves: a file (``simulation/safety.py``),
a file and a name in it (``coordination/requests.py::RequestBuilder.gap_target``), a dotted
name (``platoonlc.models.plant``, ``perception.front_bound``, ``plant.step``), a method of one
of the package's classes (``MPCPlanner._funnel``) or a config field (``planner.horizon``).
A reference that names none of the package's modules, classes or config sections (``np.ndarray``,
``faults.json``) is not the package's and is not checked."""

import dataclasses
import importlib
import importlib.util
import pkgutil
import re
from pathlib import Path

import pytest

import platoonlc
from platoonlc.config import Config

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
#: references to other projects' code that look like the package's
EXTERNAL = {"simulation.getCollisions"}  # SUMO's TraCI
#: a dotted name ending in one of these is a file name (``summary.json``), not code
FILE_TYPES = {"json", "jsonl", "md", "csv", "png", "gif", "mp4", "html", "toml", "xml", "npz",
              "parquet", "sqlite", "gz", "txt", "sumocfg", "log", "lock", "whl"}
SUBPACKAGES = [m.name for m in pkgutil.iter_modules(platoonlc.__path__) if m.ispkg]
SECTIONS = {f.name: getattr(Config(), f.name) for f in dataclasses.fields(Config)}


def _classes() -> dict[str, list[type]]:
    out: dict[str, list[type]] = {}
    for m in pkgutil.walk_packages(platoonlc.__path__, "platoonlc."):
        if m.name.endswith("__main__"):
            continue
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, type) and obj.__module__ == m.name:
                out.setdefault(name, []).append(obj)
    return out


CLASSES = _classes()


def _resolves(dotted: list[str]) -> bool:
    """``dotted`` names a module of the package, or something in one (attributes below it)."""
    for prefix in [[]] + [[p] for p in SUBPACKAGES]:
        parts = ["platoonlc", *prefix, *dotted] if dotted[0] != "platoonlc" else dotted
        for i in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            for p in parts[i:]:
                if not hasattr(obj, p):
                    break
                obj = getattr(obj, p)
            else:
                return True
            break
    return False


def _is_module(name: str) -> bool:
    """``name`` is a module or package of the package (``plant``, ``perception``)."""
    for prefix in ["platoonlc", *(f"platoonlc.{p}" for p in SUBPACKAGES)]:
        try:
            if importlib.util.find_spec(f"{prefix}.{name}") is not None:
                return True
        except ImportError:
            continue
    return False


def _has(cls: type, attr: str) -> bool:
    """The class has ``attr``: defined on it, a dataclass field, or set on ``self`` in its
    module (instance attributes)."""
    if hasattr(cls, attr) or attr in getattr(cls, "__annotations__", {}):
        return True
    source = Path(importlib.import_module(cls.__module__).__file__).read_text()
    return re.search(rf"self\.{re.escape(attr)}\b", source) is not None


def _files(path: str) -> list[Path]:
    here = [d / path for d in (ROOT, SRC / "platoonlc", SRC, ROOT / "scripts")]
    found = [p for p in here if p.is_file()]
    return found or [p for p in (SRC / "platoonlc").rglob(Path(path).name)
                     if p.as_posix().endswith("/" + path)]


def problem(ref: str) -> str | None:
    """Why ``ref`` does not resolve, or None."""
    if ref in EXTERNAL:
        return None
    m = re.fullmatch(r"([\w/]+\.py)(?::\d+(?:-\d+)?)?(?:::([\w.]+))?", ref)
    if m:
        path, name = m.groups()
        files = _files(path)
        if not files:
            return f"no file {path}"
        if name is None:
            return None
        for f in files:
            if SRC in f.parents:
                module = ".".join(f.relative_to(SRC).with_suffix("").parts)
                if _resolves(module.split(".") + name.split(".")):
                    return None
            elif re.search(rf"^(def|class) {re.escape(name)}\b", f.read_text(), re.M):
                return None  # a test or a script
        return f"{path} defines no {name}"
    m = re.fullmatch(r"([A-Z]\w*)\.(\w+)(?:\(\))?", ref)
    if m:
        cls, attr = m.groups()
        if cls in CLASSES and not any(_has(c, attr) for c in CLASSES[cls]):
            return f"{cls} has no {attr}"
        return None
    m = re.fullmatch(r"[a-z_]\w*(?:\.\w+)+(?:\(\))?", ref)
    if m is None or ref.rsplit(".", 1)[1] in FILE_TYPES:
        return None
    parts = ref.removesuffix("()").split(".")
    ours = parts[0] in ("platoonlc", *SECTIONS) or _is_module(parts[0])
    if not ours:
        return None
    if len(parts) == 2 and parts[0] in SECTIONS and hasattr(SECTIONS[parts[0]], parts[1]):
        return None
    return None if _resolves(parts) else f"neither code nor a config field: {ref}"


def references() -> list[tuple[str, int, str]]:
    out = []
    for doc in DOCS:
        for i, line in enumerate(doc.read_text().splitlines(), 1):
            out += [(doc.name, i, ref) for ref in re.findall(r"`([^`\s]+)`", line)]
    return out


def test_the_checker_tells_a_stale_reference_from_a_good_one():
    assert problem("coordination/requests.py::RequestBuilder.gap_target") is None
    assert problem("RequestBuilder.corridor_open") is None
    assert problem("planner.horizon") is None and problem("plant.step") is None
    assert problem("platoonlc.models.plant") is None
    assert problem("coordination/strategies.py::Coordinator.gap_target") is not None
    assert problem("Coordinator._request") is not None
    assert problem("planner.no_such_field") is not None
    assert problem("np.ndarray") is None  # not the package's


@pytest.mark.parametrize("doc", [d.name for d in DOCS])
def test_every_code_reference_in_the_docs_resolves(doc):
    bad = [f"{name}:{line}: `{ref}`: {problem(ref)}" for name, line, ref in references()
           if name == doc and problem(ref) is not None]
    assert not bad, "\n".join(bad)


def deviation_anchors() -> list[str]:
    """The stable names of docs/deviations.md, one per item, in order."""
    text = (ROOT / "docs" / "deviations.md").read_text()
    items = re.findall(r"^ *\d+[a-z]?\. (.{0,60})", text, re.M)
    names = [m.group(1) for m in map(re.compile(r'<a id="([a-z0-9-]+)"></a>\*\*').match, items)
             if m]
    assert len(names) == len(items), "every deviation has its <a id=...> name"
    return names


def test_every_deviation_has_a_stable_name_and_every_reference_to_one_resolves():
    names = deviation_anchors()
    assert len(names) == len(set(names)) > 50
    from platoonlc.experiment.ablation import VARIANTS

    refs = {v.deviation for v in VARIANTS if v.deviation}
    for path in [*(SRC / "platoonlc").rglob("*.py"), *(ROOT / "tests").rglob("*.py"), *DOCS]:
        refs |= set(re.findall(r"deviations\.md#([a-z0-9-]+)", path.read_text()))
    assert refs - set(names) == set(), "names that docs/deviations.md does not have"
    assert len(refs) > 20
    # The code names deviations by name, not by their number (which moves).
    numbered = [f"{p.name}: {m}" for p in (SRC / "platoonlc").rglob("*.py")
                for m in re.findall(r"deviations?(?:\.md)? \d+[a-z]?\b", p.read_text())]
    assert not numbered, numbered
