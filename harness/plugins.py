"""Plug-ins: a plant or a law from the user's own code, named by a reference.

A reference is what a scenario writes where it would write a registered name:

- ``package.module:attribute`` — an attribute of an importable module (on ``sys.path``);
- ``package.module`` — the module itself is the plant or law;
- ``file.py:attribute`` or ``file.py`` — a Python file, relative to the scenario file's
  folder (absolute in the resolved scenario, so a log and a sweep's workers find it again);

or an installed package's entry point (groups ``el_harness.plants`` and ``el_harness.laws``),
found by its name. Naming a reference runs that code, as running a Python script does.

A log records each plug-in's reference and the SHA-256 of its source files
(``_tags.sources_sha256``). ``harness replay --verify`` never runs code that came inside a
log: it locates the referenced files in the user's environment *without executing them*
(:func:`locate`), compares their hash with the log's, and imports only when they match.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from el_harness.errors import InputError

GROUPS = {"plant": "el_harness.plants", "law": "el_harness.laws"}


def is_reference(text: str) -> bool:
    """Whether ``text`` names code (a module, a ``.py`` file) rather than a registered name."""
    return isinstance(text, str) and (":" in text or text.endswith(".py") or "." in text)


def _split(ref: str) -> tuple[str, str | None]:
    target, _, attr = ref.partition(":")
    if ref.count(":") > 1 or not target or (":" in ref and not attr.isidentifier()):
        raise InputError(f"plug-in reference {ref!r} must be 'module:attribute', 'module', 'file.py:attribute' "
                         f"or 'file.py'")
    return target, (attr or None)


def canonical(ref: str, base: Path | None) -> str:
    """``ref`` with a relative ``.py`` path made absolute against ``base`` (a scenario's folder)."""
    target, attr = _split(ref)
    if target.endswith(".py"):
        path = Path(target).expanduser()
        if not path.is_absolute():
            path = (base or Path.cwd()) / path
        target = str(path.resolve())
    return target + (f":{attr}" if attr else "")


def _file_module_name(path: Path) -> str:
    """A module name for a plug-in file, from its content: the same in every process and for
    every copy of the file. numba's cache keeps a compiled loop's kernels with the name of the
    module they came from and imports it to load them; the loop is keyed on the tag, which the
    content names too (a name from the path broke a cached loop for a copied project)."""
    h = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    return f"el_harness_plugin_{stem}_{h}"


def source_set(origin: Path, top_init: Path | None) -> tuple[Path, list[Path]]:
    """(folder, files) a plug-in's kernels may come from: the module's file alone, or every
    ``*.py`` of its top-level package (``top_init``, that package's ``__init__.py``)."""
    if top_init is not None and top_init.name == "__init__.py":
        folder = top_init.resolve().parent
        return folder, sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)
    origin = origin.resolve()
    return origin.parent, [origin]


def files_sha256(folder: Path, paths: list[Path]) -> str:
    """SHA-256 over the files' paths (relative to ``folder``) and bytes."""
    h = hashlib.sha256()
    for p in paths:
        h.update(p.relative_to(folder).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def locate(ref: str) -> tuple[Path, list[Path]] | None:
    """The source set (:func:`source_set`) of a canonical reference, found without executing
    the plug-in's own module (None: not found). For a module inside a package, the parent
    packages are imported: installed code of the user's environment."""
    target, _ = _split(ref)
    if target.endswith(".py"):
        path = Path(target)
        return source_set(path, None) if path.is_file() else None
    try:
        spec = importlib.util.find_spec(target)
        top = importlib.util.find_spec(target.split(".")[0]) if "." in target else None
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return None
    top_init = Path(top.origin) if top is not None and top.origin else None
    if top is None and spec.submodule_search_locations:  # the reference is a package itself
        top_init = Path(spec.origin)
    return source_set(Path(spec.origin), top_init)


def load(ref: str, kind: str):
    """Imports a canonical reference's object; InputError in one line when it cannot be."""
    target, attr = _split(ref)
    try:
        if target.endswith(".py"):
            path = Path(target)
            if not path.is_file():
                raise InputError(f"{kind} plug-in {ref!r}: no such file {path}")
            name = _file_module_name(path)
            module = sys.modules.get(name)
            if module is None:
                spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(spec)
                sys.modules[name] = module
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[name]
                    raise
        else:
            module = importlib.import_module(target)
    except InputError:
        raise
    except ModuleNotFoundError as e:
        raise InputError(f"{kind} plug-in {ref!r} cannot be imported: no module named {e.name!r} "
                         f"(install it, or put it on PYTHONPATH; on Dask, on every worker)") from None
    except Exception as e:
        raise InputError(f"{kind} plug-in {ref!r} failed to import: {type(e).__name__}: {e}") from None
    if attr is None:
        return module
    try:
        return getattr(module, attr)
    except AttributeError:
        raise InputError(f"{kind} plug-in {ref!r}: module {target!r} has no attribute {attr!r}") from None


def entry_point(name: str, kind: str) -> str | None:
    """The reference of the installed entry point ``name`` in ``kind``'s group, or None."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=GROUPS[kind]):
        if ep.name == name:
            return ep.value.replace(" ", "")
    return None


def entry_point_names(kind: str) -> list[str]:
    from importlib.metadata import entry_points

    return sorted(ep.name for ep in entry_points(group=GROUPS[kind]))


class Registry:
    """The plants or the laws: built-ins by name, plug-ins by name, reference or entry point.

    Args:
      kind: ``"plant"`` or ``"law"``.
      builtins: built-in name -> module path.
      contract: the kind's contract module (``missing(obj)`` lists what an object lacks).
      contract_doc: where the contract is documented, for error messages.
      what: how an unknown name is described (``"model"``, ``"controller law"``).
    """

    def __init__(self, kind: str, builtins: dict[str, str], contract, contract_doc: str, what: str):
        self.kind, self.builtins, self.contract, self.contract_doc, self.what = kind, builtins, contract, \
            contract_doc, what
        self._plugins: dict[str, object] = {}
        self._references: dict[int, str] = {}
        self._by_tag: dict[type, object] = {}
        self._tags: dict[int, tuple] = {}

    def get(self, name, base: Path | None = None):
        """The plant or law ``name`` names; ``base`` resolves a relative ``.py`` reference."""
        if isinstance(name, str) and name in self.builtins:
            return importlib.import_module(self.builtins[name])
        found = self._resolve(name, base) if isinstance(name, str) and name else None
        if found is None:
            import difflib

            names = self.known()
            near = difflib.get_close_matches(str(name), names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise InputError(f"unknown {self.what} {name!r} (known: {', '.join(names)}; or a plug-in "
                             f"'module:attribute' / 'file.py:attribute'){hint}")
        return found

    def _resolve(self, name: str, base):
        if name in self._plugins:
            return self._plugins[name]
        if is_reference(name):
            ref = canonical(name, base)
            obj = load(ref, self.kind)
            known = self._plugins.get(getattr(obj, "NAME", None))
            return known if known is obj else self.register(obj, ref)
        ref = entry_point(name, self.kind)
        if ref is not None:
            return self.register(load(ref, self.kind), ref)
        return None

    def register(self, obj, reference: str | None = None):
        """Registers a plug-in under its ``NAME``; returns it.

        ``reference`` (``module:attribute``, ``file.py:attribute``) is how another process finds
        it again (a log's verification, a pool's workers); a module registered without one is
        found by its own name. One-line InputError when the contract is not met or the name is
        another's.
        """
        shown = reference or repr(obj)
        gone = self.contract.missing(obj)
        if gone:
            raise InputError(f"{self.kind} plug-in {shown} lacks {', '.join(gone)} (see {self.contract_doc})")
        name = obj.NAME
        if not isinstance(name, str) or not name or is_reference(name):
            raise InputError(f"{self.kind} plug-in {shown}: NAME must be a plain name (no ':', '.'), got {name!r}")
        if name in self.builtins or (name in self._plugins and self._plugins[name] is not obj):
            raise InputError(f"{self.kind} plug-in {shown}: the name {name!r} is already another {self.kind}'s")
        import types

        if reference is None and isinstance(obj, types.ModuleType):
            reference = obj.__name__
        self._plugins[name] = obj
        if reference is not None:
            self._references[id(obj)] = reference
        return obj

    def is_builtin(self, obj) -> bool:
        return obj.NAME in self.builtins and self._plugins.get(obj.NAME) is not obj

    def reference(self, obj) -> str:
        """What a scenario and a log name ``obj`` by: a built-in's name, a plug-in's reference
        (its ``NAME`` when it was registered from code without one)."""
        return obj.NAME if self.is_builtin(obj) else self._references.get(id(obj), obj.NAME)

    def record(self, obj) -> dict | None:
        """A log's record of a plug-in (None for a built-in)."""
        from el_harness import _tags

        if self.is_builtin(obj):
            return None
        return {"kind": self.kind, "name": obj.NAME, "reference": self.reference(obj),
                "sources_sha256": _tags.sources_sha256(obj)}

    def known(self) -> list[str]:
        """Every name ``get`` takes without a reference: built-ins, registered, entry points."""
        return sorted(set(self.builtins) | set(self._plugins) | set(entry_point_names(self.kind)))

    def tag(self, obj) -> tuple:
        """The object's tag, what the compiled loops dispatch on (``el_harness._tags``)."""
        from el_harness import _tags

        key = id(obj)
        if key not in self._tags:
            # what the compiled code takes from the object: its sources, unless its contract
            # says less (a pure-Python law, controllers.contract.compiled_sha256)
            digest = getattr(self.contract, "compiled_sha256", _tags.sources_sha256)
            cls = _tags.tag_class(self.kind, obj.NAME, digest(obj))
            self._by_tag[cls] = obj
            self._tags[key] = cls(0)
        return self._tags[key]

    def by_tag(self, cls: type):
        """The plant or law whose tag class is ``cls`` (the compiled dispatch's lookup), or None."""
        return self._by_tag.get(cls)
