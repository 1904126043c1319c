"""The schema engine: declarative, validated configuration dataclasses read from nested dicts (TOML).

A configuration is a frozen dataclass (`Scene` in config/scene.py) whose fields are either keys, declared with
`key(kind, default, gt=..., le=..., choices=...)`, or sections, declared with `section()`, each a frozen
dataclass of keys. Cross-key declarations are `Group` (alternative forms of the same data, such as E + nu or
lambda + mu) and `Rule` (incompatible combinations). A `Schema` built from these validates a nested dict:
every problem found (unknown keys with the nearest valid one, types, ranges, relative ranges, combinations)
is collected and raised together in one `SceneError`, before any simulation work. Command line overrides
("section.key=value") are applied by the same schema.

Nothing here knows about balls or floors: the scene definition is config/scene.py. Pure Python (no dolfinx,
petsc4py or gmsh).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

# Kinds of values.
FLOAT, INT, BOOL, STR, STR_LIST, STEPS_OR_SECONDS = "float", "int", "bool", "str", "list of str", "steps|time"
VECTOR3 = "3 floats"  # a vector [x, y, z] of finite numbers
STEM = "__stem__"  # pseudo key holding the scene file stem while defaults are resolved


class SceneError(ValueError):
    """An invalid scene; `errors` lists every problem found, one string each."""

    def __init__(self, errors: Sequence[str], source: str = "<dict>") -> None:
        self.errors = list(errors)
        self.source = source
        n = len(self.errors)
        head = f"{source}: {n} problem{'' if n == 1 else 's'} in the scene:"
        super().__init__("\n".join([head, *(f"  {e}" for e in self.errors)]))


# ---------------------------------------------------------------------------------------------- declarations


@dataclass(frozen=True)
class Ref:
    """A bound given by another key's value times `factor`, e.g. ball.radius/4."""

    key: str
    factor: float = 1.0
    label: str = ""

    def text(self) -> str:
        """How the bound reads in messages."""
        return self.label or (self.key if self.factor == 1.0 else f"{self.factor:g}*{self.key}")


@dataclass(frozen=True)
class Spec:
    """Kind, default and allowed values of one key, and its unit and meaning (docs/scene-keys.md)."""

    kind: str
    default: Any = None  # a value, None (optional / derived later), or a callable(values) -> value
    gt: float | Ref | None = None
    ge: float | Ref | None = None
    lt: float | Ref | None = None
    le: float | Ref | None = None
    choices: tuple = ()  # allowed values (allowed items for STR_LIST)
    nonempty: bool = False
    unit: str = ""  # SI unit of a number ("1": dimensionless), for docs/scene-keys.md (config/reference.py)
    doc: str = ""  # what the key means, one sentence, for docs/scene-keys.md


def key(kind: str, default: Any = None, **limits: Any) -> Any:
    """Declare one key (a dataclass field carrying its `Spec`)."""
    return field(metadata={"spec": Spec(kind, default, **limits)})


def section() -> Any:
    """Declare a section field of the top-level configuration."""
    return field(metadata={"section": True})


@dataclass(frozen=True)
class Group:
    """Alternative forms of the same data in one section: give keys of one form only, all of them."""

    section: str
    forms: tuple[tuple[str, ...], ...]
    names: tuple[str, ...]  # form names, stored in `record` when given
    record: str | None = None  # dataclass field recording the form used
    complete: Callable[[str, dict[str, float]], dict[str, float]] | None = None  # fills the other forms


@dataclass(frozen=True)
class Rule:
    """An incompatible combination: checked when all `keys` hold valid values."""

    keys: tuple[str, ...]
    violated: Callable[[dict[str, Any]], bool]
    message: Callable[[dict[str, Any]], str]


# ----------------------------------------------------------------------------------------- formatting


def fmt(value: Any) -> str:
    """A value as it would read in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "a table"
    return repr(value)


def _num(x: float) -> str:
    """A bound in messages."""
    return f"{x:.12g}"


def plain(value: Any) -> Any:
    """Tuples to lists, for dicts and JSON."""
    return list(value) if isinstance(value, tuple) else value


def toml_value(value: Any) -> str:
    """A scalar or list of strings as TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=True)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def _suggest(word: str, candidates: Iterable[str]) -> str | None:
    """The closest candidate, or None."""
    found = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return found[0] if found else None


def _kind_name(value: Any) -> str:
    """What a TOML value is, for messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a table"
    return type(value).__name__


# ----------------------------------------------------------------------------------------- conversion


class _Bad(Exception):
    """A value of the wrong kind (the message says what is expected)."""


_SECONDS = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*s\s*$")


def _to_int(value: Any) -> int:
    """An int, or an integral float."""
    if isinstance(value, bool):
        raise _Bad("expected an integer, got a boolean")
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if math.isfinite(value) and value == int(value):
            return int(value)
        raise _Bad("expected an integer")
    raise _Bad(f"expected an integer, got {_kind_name(value)}")


def _convert(kind: str, value: Any) -> Any:
    """`value` as the Python type of `kind`; raises _Bad."""
    if kind == FLOAT:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Bad(f"expected a number, got {_kind_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise _Bad("expected a finite number")
        return value
    if kind == INT:
        return _to_int(value)
    if kind == BOOL:
        if not isinstance(value, bool):
            raise _Bad(f"expected true or false, got {_kind_name(value)}")
        return value
    if kind == STR:
        if not isinstance(value, str):
            raise _Bad(f"expected a string, got {_kind_name(value)}")
        return value
    if kind == STR_LIST:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise _Bad(f"expected a list of strings, got {_kind_name(value)}")
        return tuple(value)
    if kind == VECTOR3:
        if (not isinstance(value, (list, tuple)) or len(value) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            got = fmt(list(value)) if isinstance(value, (list, tuple)) else _kind_name(value)
            raise _Bad(f"expected a list of 3 numbers [x, y, z], got {got}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise _Bad("expected 3 finite numbers")
        return out
    if kind == STEPS_OR_SECONDS:
        expected = "expected a number of steps >= 1 or a wall time like '600s'"
        if isinstance(value, str):
            m = _SECONDS.match(value)
            if not m or float(m.group(1)) <= 0.0:
                raise _Bad(expected)
            return f"{m.group(1)}s"
        try:
            steps = _to_int(value)
        except _Bad:
            raise _Bad(expected) from None
        if steps < 1:
            raise _Bad(expected)
        return steps
    raise AssertionError(kind)


def _bound_text(spec: Spec, values: dict[str, Any], bad: set[str]) -> str:
    """'> 0 and <= ball.radius (= 0.01)' etc."""
    parts = []
    for op, bound in ((">", spec.gt), (">=", spec.ge), ("<", spec.lt), ("<=", spec.le)):
        if isinstance(bound, Ref):
            ref = values.get(bound.key)
            shown = "" if ref is None or bound.key in bad else f" (= {_num(ref * bound.factor)})"
            parts.append(f"{op} {bound.text()}{shown}")
        elif bound is not None:
            parts.append(f"{op} {_num(bound)}")
    return " and ".join(parts)


def _in_bounds(spec: Spec, value: float, values: dict[str, Any], bad: set[str], refs: bool) -> bool | None:
    """Whether `value` satisfies the constant (refs False) or the key-relative (refs True) bounds.

    None when a relative bound cannot be evaluated (its key is missing or invalid).
    """
    checks = ((spec.gt, lambda b: value > b), (spec.ge, lambda b: value >= b),
              (spec.lt, lambda b: value < b), (spec.le, lambda b: value <= b))
    for bound, holds in checks:
        if bound is None or isinstance(bound, Ref) != refs:
            continue
        if isinstance(bound, Ref):
            ref = values.get(bound.key)
            if bound.key in bad or ref is None:
                return None
            bound = ref * bound.factor
        if not holds(bound):
            return False
    return True


def _check_value(name: str, spec: Spec, value: Any, note: str) -> str | None:
    """Choice and emptiness problems of one converted value, or None."""
    if spec.nonempty and value == "":
        return f"{name} = ''{note}: must not be empty"
    if not spec.choices:
        return None
    allowed = ", ".join(fmt(c) for c in spec.choices)
    if spec.kind == STR_LIST:
        problems = []
        for item in value:
            if item not in spec.choices:
                guess = _suggest(item, spec.choices)
                hint = f"; did you mean {guess!r}?" if guess else ""
                problems.append(f"unknown item {item!r}{hint}")
        seen = [item for i, item in enumerate(value) if item in value[:i]]
        problems += [f"duplicate item {item!r}" for item in dict.fromkeys(seen)]
        if problems:
            return f"{name} = {fmt(list(value))}{note}: {'; '.join(problems)} (allowed items: {allowed})"
        return None
    if value not in spec.choices:
        guess = _suggest(value, [str(c) for c in spec.choices]) if isinstance(value, str) else None
        hint = f"; did you mean {guess!r}?" if guess else ""
        return f"{name} = {fmt(value)}{note}: must be one of {allowed}{hint}"
    return None


def parse_override(text: str) -> tuple[str, Any]:
    """Split "section.key=value" into (dotted key, value).

    The value is read as a TOML value (number, bool, quoted string, list), else taken as a bare string.

    Raises:
        ValueError: no '=' or an empty key.
    """
    name, eq, raw = text.partition("=")
    name = name.strip()
    if not eq or not name:
        raise ValueError(f"--set {text!r}: expected section.key=value")
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        return name, raw.strip()
    if set(parsed) != {"v"}:
        return name, raw.strip()
    return name, parsed["v"]


# ------------------------------------------------------------------------------------------- the schema


class Schema:
    """The keys of a configuration class, in resolution order, with its groups and rules.

    Args:
        root: the top-level frozen dataclass (keys and sections).
        sections: {section name: its dataclass}.
        groups, rules: the cross-key declarations.
    """

    def __init__(self, root: type, sections: Mapping[str, type], groups: Sequence[Group] = (),
                 rules: Sequence[Rule] = ()) -> None:
        self.root = root
        self.groups = tuple(groups)
        self.rules = tuple(rules)
        self.top: dict[str, Spec] = {}
        self.sections: dict[str, type] = {}
        self.keys: dict[str, Spec] = {}  # dotted name -> spec, in resolution order
        for f in dataclasses.fields(root):
            if "spec" in f.metadata:
                self.top[f.name] = self.keys[f.name] = f.metadata["spec"]
            elif "section" in f.metadata:
                cls = sections[f.name]
                self.sections[f.name] = cls
                for g in dataclasses.fields(cls):
                    if "spec" in g.metadata:
                        self.keys[f"{f.name}.{g.name}"] = g.metadata["spec"]

    def section_keys(self, name: str) -> list[str]:
        """Keys of one section, in order."""
        return [k.partition(".")[2] for k in self.keys if k.startswith(name + ".")]

    # -- dicts ------------------------------------------------------------------------------------------
    def section_dict(self, name: str, obj: Any) -> dict[str, Any]:
        """One section as a dict (None values and the unused forms of a group left out)."""
        skip: set[str] = set()
        for g in self.groups:
            if g.section == name and g.record is not None:
                active = getattr(obj, g.record)
                for form, form_name in zip(g.forms, g.names, strict=True):
                    if form_name != active:
                        skip.update(form)
        out = {}
        for f in dataclasses.fields(obj):
            if "spec" in f.metadata and f.name not in skip:
                value = getattr(obj, f.name)
                if value is not None:
                    out[f.name] = plain(value)
        return out

    def to_dict(self, obj: Any) -> dict[str, Any]:
        """The resolved configuration as a nested dict (defaults filled in, None values left out)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(obj):
            if "spec" in f.metadata:
                value = getattr(obj, f.name)
                if value is not None:
                    out[f.name] = plain(value)
            elif "section" in f.metadata:
                out[f.name] = self.section_dict(f.name, getattr(obj, f.name))
        return out

    # -- checking ---------------------------------------------------------------------------------------
    def _unknown(self, sec: str | None, name: str, value: Any) -> str:
        """Message for an unknown key (sec None: top level), with the nearest allowed name."""
        dotted = name if sec is None else f"{sec}.{name}"
        shown = "" if isinstance(value, Mapping) or value is None else f" (value {fmt(value)})"
        if sec is None:
            what = "section" if isinstance(value, Mapping) else "key"
            allowed = [*self.top, *self.sections]
            guess = _suggest(name, allowed)
            if guess is None:  # a key that belongs in a section?
                guess = next((k for k in self.keys if k.endswith("." + name)), None) or _suggest(name, self.keys)
        else:
            what = "key"
            allowed = self.section_keys(sec)
            guess = _suggest(name, allowed)
            guess = f"{sec}.{guess}" if guess else None
            if guess is None:  # a key of another section, or of the top level?
                guess = next((k for k in self.keys if k == name or k.endswith("." + name)), None)
        if guess is not None:
            return f"unknown {what} '{dotted}'{shown}; did you mean '{guess}'?"
        where = "at the top level" if sec is None else f"in [{sec}]"
        return f"unknown {what} '{dotted}'{shown}; allowed {where}: {', '.join(allowed)}"

    def _structure(self, data: Mapping[str, Any], errors: list[str]) -> dict[str, Any]:
        """Flat {dotted key: value} of the known keys given (None values count as not given)."""
        given: dict[str, Any] = {}
        for top, value in data.items():
            if top in self.sections:
                if value is None:
                    continue
                if not isinstance(value, Mapping):
                    errors.append(f"{top} = {fmt(value)}: expected a table [{top}]")
                    continue
                names = self.section_keys(top)
                for name, sub in value.items():
                    if name not in names:
                        errors.append(self._unknown(top, name, sub))
                    elif sub is not None:
                        given[f"{top}.{name}"] = sub
            elif top in self.top:
                if value is not None:
                    given[top] = value
            else:
                errors.append(self._unknown(None, top, value))
        return given

    def _groups(self, given: dict[str, Any], errors: list[str]) -> tuple[set[str], dict[str, str | None]]:
        """Check the alternative forms; return (keys of unused forms, {group section: form name used})."""
        unused: set[str] = set()
        used: dict[str, str | None] = {}
        for g in self.groups:
            dotted = [[f"{g.section}.{k}" for k in form] for form in g.forms]
            present = [i for i, form in enumerate(dotted) if any(k in given for k in form)]
            if len(present) > 1:
                alternatives = " or ".join(" + ".join(form) for form in dotted)
                got = ", ".join(f"{k} = {fmt(given[k])}" for form in dotted for k in form if k in given)
                errors.append(f"{g.section}: give either {alternatives}, not both (got {got})")
            elif len(present) == 1:
                form = dotted[present[0]]
                have = [k for k in form if k in given]
                for k in form:
                    if k not in given:
                        errors.append(f"{have[0]} needs {k} (got {have[0]} = {fmt(given[have[0]])}; "
                                      f"give all of {' + '.join(form)}, or none)")
            if not present:  # the form with defaults, if any
                present = [i for i, form in enumerate(g.forms)
                           if all(self.keys[f"{g.section}.{k}"].default is not None for k in form)][:1]
            used[g.section] = g.names[present[0]] if present else None
            for i, form in enumerate(dotted):
                if present and i != present[0]:
                    unused.update(form)
        return unused, used

    def validate(self, data: Mapping[str, Any], source: str, stem: str) -> Any:
        """Check everything, then build the configuration; raises SceneError listing all problems."""
        if not isinstance(data, Mapping):
            raise SceneError([f"a scene must be a table of sections, got {_kind_name(data)}"], source)
        errors: list[str] = []
        given = self._structure(data, errors)
        unused, forms = self._groups(given, errors)

        values: dict[str, Any] = {STEM: stem}
        bad: set[str] = set()
        defaulted: set[str] = set()
        for name, spec in self.keys.items():  # convert, fill defaults, constant bounds and choices, in order
            if name in given:
                try:
                    value = _convert(spec.kind, given[name])
                except _Bad as exc:
                    errors.append(f"{name} = {fmt(given[name])}: {exc}")
                    bad.add(name)
                    continue
            elif name in unused:
                value = None
            elif callable(spec.default):
                try:
                    value = spec.default({k: x for k, x in values.items() if k not in bad})
                except KeyError:  # derived from an invalid value, which is reported already
                    bad.add(name)
                    continue
                defaulted.add(name)
            else:
                value = spec.default
                defaulted.add(name)
            values[name] = value
            if value is None:
                continue
            note = " (default)" if name in defaulted else ""
            problem = _check_value(name, spec, value, note)
            if problem is None and isinstance(value, (int, float)) and not isinstance(value, bool):
                if _in_bounds(spec, value, values, bad, refs=False) is False:
                    problem = f"{name} = {fmt(value)}{note}: must be {_bound_text(spec, values, bad)}"
            if problem is not None:
                errors.append(problem)
                bad.add(name)

        for name, spec in self.keys.items():  # bounds relative to other keys
            value = values.get(name)
            if name in bad or value is None or isinstance(value, (str, bool, tuple)):
                continue
            if _in_bounds(spec, value, values, bad, refs=True) is False:
                note = " (default)" if name in defaulted else ""
                errors.append(f"{name} = {fmt(value)}{note}: must be {_bound_text(spec, values, bad)}")
                bad.add(name)

        for rule in self.rules:
            if all(k in values and k not in bad for k in rule.keys) and rule.violated(values):
                errors.append(rule.message(values))

        if errors:
            raise SceneError(errors, source)

        top = {k: values[k] for k in self.top}
        sections = {}
        for name, cls in self.sections.items():
            kw = {k: values[f"{name}.{k}"] for k in self.section_keys(name)}
            for g in self.groups:
                if g.section == name and forms[name] is not None:
                    if g.complete is not None:
                        kw.update(g.complete(forms[name], kw))
                    if g.record is not None:
                        kw[g.record] = forms[name]
            sections[name] = cls(**kw)
        return self.root(**top, **sections, source=source, _raw=copy.deepcopy(dict(data)))

    # -- overrides --------------------------------------------------------------------------------------
    def apply_overrides(self, data: Mapping[str, Any],
                        overrides: Sequence[str]) -> tuple[dict[str, Any], list[str]]:
        """A copy of `data` with the overrides set; an override of one form drops the file's other forms."""
        out = copy.deepcopy(dict(data))
        errors: list[str] = []
        if isinstance(overrides, str):
            overrides = [overrides]
        from_overrides: set[str] = set()
        for text in overrides:
            try:
                name, value = parse_override(str(text))
            except ValueError as exc:
                errors.append(str(exc))
                continue
            parts = name.split(".")
            if len(parts) == 1 and name in self.top:
                out[name] = value
            elif len(parts) == 2 and parts[0] in self.sections and parts[1] in self.section_keys(parts[0]):
                sec, sub = parts
                if out.get(sec) is None:
                    out[sec] = {}
                table = out[sec]
                if not isinstance(table, dict):
                    continue  # reported by the validation ("expected a table")
                table[sub] = value
                for g in self.groups:
                    if g.section == sec and any(sub in form for form in g.forms):
                        for form in g.forms:
                            if sub not in form:
                                for k in form:
                                    if f"{sec}.{k}" not in from_overrides:
                                        table.pop(k, None)
            else:
                sec = parts[0] if len(parts) == 2 and parts[0] in self.sections else None
                errors.append(f"--set {text}: " + self._unknown(sec, parts[-1] if sec else name, value))
                continue
            from_overrides.add(name)
        return out, errors

    def build(self, data: Mapping[str, Any], source: str, stem: str, overrides: Sequence[str]) -> Any:
        """Apply overrides and validate, reporting override and scene problems together."""
        merged, override_errors = self.apply_overrides(data, overrides)
        try:
            obj = self.validate(merged, source, stem)
        except SceneError as exc:
            raise SceneError([*override_errors, *exc.errors], source) from None
        if override_errors:
            raise SceneError(override_errors, source)
        return obj
