"""One import root: everything installs under el_harness, a wheel holds every subpackage, and
a user's own top-level ``models`` / ``controllers`` packages never collide with the harness's."""

import subprocess
import sys
import textwrap
import tomllib
import zipfile

import pytest

from conftest import ROOT

PACKAGES = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]


def _source_packages():
    """Every folder of the sources that holds an ``__init__.py``, as its el_harness name."""
    roots = {"harness": "el_harness", "models": "el_harness.models", "controllers": "el_harness.controllers"}
    found = set()
    for folder, name in roots.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((name, *rel)))
    return found


def test_every_source_package_is_listed_for_the_wheel():
    assert set(PACKAGES) == _source_packages()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(ROOT)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (path,) = out.glob("el_harness-*.whl")
    with zipfile.ZipFile(path) as z:
        return z.namelist()


def test_the_wheel_holds_every_subpackage_its_data_and_nothing_else_at_the_top(wheel):
    tops = {name.split("/")[0] for name in wheel}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"el_harness"}
    for pkg in PACKAGES:
        assert pkg.replace(".", "/") + "/__init__.py" in wheel, pkg
    assert "el_harness/models/two_link_arm.xml" in wheel and "el_harness/models/mass_on_car.xml" in wheel
    scenarios = {p.name for p in (ROOT / "harness" / "sim" / "scenarios").glob("*.toml")}
    assert scenarios and {n.rsplit("/", 1)[1] for n in wheel if n.startswith("el_harness/sim/scenarios/")} == scenarios
    sources = {f"el_harness/{p.relative_to(ROOT / 'harness').as_posix()}" for p in (ROOT / "harness").rglob("*.py")
               if "__pycache__" not in p.parts}
    assert sources <= set(wheel), sorted(sources - set(wheel))


LOADED = """
import runpy, sys
sys.argv = ["harness", "list"]
try:
    runpy.run_module("{module}", run_name="__main__", alter_sys=True)
except SystemExit as e:
    code = e.code
names = sorted(k for k in sys.modules if k.split(".")[0] in ("harness", "models", "controllers", "el_harness"))
same = sys.modules.get("harness", sys.modules["el_harness"]) is sys.modules["el_harness"]
print(code, same, " ".join(names), file=sys.stderr)
"""


@pytest.mark.parametrize("module", ["harness", "el_harness"])
def test_python_m_from_the_checkout_loads_each_file_under_one_name(module):
    """``python -m harness`` from the repository root finds ./harness first: it must hand over
    to el_harness, not load the package a second time as ``harness.*``."""
    proc = subprocess.run([sys.executable, "-c", LOADED.format(module=module)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    code, same, *names = proc.stderr.strip().splitlines()[-1].split()
    assert code == "0" and "arm-nfctsm" in proc.stdout, proc.stderr[-1000:]
    assert same == "True"  # the folder's __init__ ran once, as el_harness: ``harness`` is an alias
    others = [n for n in names if not n.startswith("el_harness")]
    assert others == (["harness"] if module == "harness" else []), others
    assert "el_harness.sim.scenario" in names


def test_a_project_with_its_own_models_and_controllers_packages(tmp_path):
    for pkg in ("models", "controllers"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text(f"OWNER = 'user {pkg}'\n")
    script = textwrap.dedent("""
        import models, controllers
        from el_harness.sim import runner, scenario
        r = runner.run(scenario.load("arm-computed-torque", duration=0.05), "engine")
        print(models.OWNER, controllers.OWNER, r.status)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["user", "models", "user", "controllers", "completed"]
    cli = subprocess.run([sys.executable, "-m", "el_harness", "run", "arm-computed-torque", "--duration", "0.05",
                          "--out", str(tmp_path / "logs")], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr[-2000:]


# docs/architecture.md, "Packages": each floor imports only from the floors below it.
FLOORS = [{"cli", "__main__"}, {"reproduce", "sweep"}, {"replay", "foxglove"}, {"validate"}, {"sim"}, {"log"},
          {"models", "controllers"},
          {"errors", "status", "inputs", "signals", "pools", "safeout", "plots", "numfmt", "progress", "_compiling", "_numba_cache", "_exports",
           "_tags", "plugins", ""}]


def _unit(path):
    rel = path.relative_to(ROOT)
    if rel.parts[0] in ("models", "controllers"):
        return rel.parts[0]
    first = rel.relative_to("harness").parts[0].removesuffix(".py")
    return "" if first == "__init__" else first


def _floor(unit):
    return next(i for i, units in enumerate(FLOORS) if unit in units)


def test_packages_import_only_downward():
    import ast

    upward = []
    for folder in ("harness", "models", "controllers"):
        for path in (ROOT / folder).rglob("*.py"):
            if "__pycache__" in path.parts:
                continue
            unit = _unit(path)
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("el_harness"):
                    names = ([f"el_harness.{a.name}" for a in node.names] if node.module == "el_harness"
                             else [node.module])
                elif isinstance(node, ast.Import):
                    names = [a.name for a in node.names if a.name.startswith("el_harness")]
                else:
                    continue
                for name in names:
                    target = name.split(".")[1] if "." in name else ""
                    target = "" if target == "__version__" else target
                    if target != unit and _floor(target) < _floor(unit):
                        upward.append(f"{path.relative_to(ROOT)} imports {name}")
    assert upward == []


@pytest.mark.parametrize("package", ["el_harness.sim", "el_harness.log", "el_harness.sweep", "el_harness.reproduce",
                                     "el_harness.validate"])
def test_each_public_name_resolves(package):
    import importlib

    mod = importlib.import_module(package)
    names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
    assert names
    for name in names:
        assert getattr(mod, name) is not None, name
    with pytest.raises(AttributeError):
        getattr(mod, "no_such_name")
