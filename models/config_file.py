"""Config files (YAML) read into validated pydantic models: one mechanism for every loader, so each
problem is one line naming the file, the key and what is wrong (`paper.yaml: agent.batch_size: ...`).

Lives in `models/` (which imports nothing of the project) so that the parameter sets and every
config above them share it; each loader passes its own error type.
"""

from __future__ import annotations

import difflib
import stat
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import AfterValidator, BaseModel, ValidationError, ValidationInfo

M = TypeVar("M", bound=BaseModel)
ErrorType = Callable[[str], Exception]
_MAX_PROBLEMS = 3
_MAX_BYTES = 64 * 2**20  # far above any config or drive cycle
_ON_LOAD = "check the files it names"  # the validation context of `validate`


def read_text(path: Path, what: str, error: ErrorType) -> str:
    """A text file's contents (UTF-8, BOM allowed); a missing, unreadable, binary or non-UTF-8 file is
    one line naming the file (and the line of the first bad byte)."""
    try:
        st = Path(path).stat()
        if not stat.S_ISREG(st.st_mode):  # a directory, a FIFO or /dev/zero: never read to the end
            raise error(f"{path}: not a regular file, so not a {what} file")
        if st.st_size > _MAX_BYTES:
            raise error(f"{path}: {st.st_size / 2**20:.0f} MiB, too large for a {what} file")
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: {what} file not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file: {exc.strerror}") from None
    if b"\0" in data:
        raise error(f"{path}: a binary file, not a {what} file (it contains NUL bytes)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error(f"{path}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x}); save the {what} file "
                    "as UTF-8") from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """safe_load that refuses a key given twice in one mapping (YAML keeps the last one, silently) and
    a key that is not a string (YAML reads `on`, `no`, `1` as a boolean or a number)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, str):
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key_node.value!r} is read as {type(key).__name__}, not a name; quote it",
                    key_node.start_mark)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"key {key!r} given twice",
                                                        key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def parse_yaml(text: str, source: str | Path, error: ErrorType) -> Any:
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        context = ""
        if exc.context and exc.context_mark and exc.context_mark is not mark:
            context = f" ({exc.context} at line {exc.context_mark.line + 1}, column {exc.context_mark.column + 1})"
        raise error(f"{source}: {where}not valid YAML: {exc.problem}{context}") from None
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML: {' '.join(str(exc).split())}") from None


def load_yaml_mapping(path: Path, what: str, error: ErrorType) -> dict:
    """A YAML file whose top level is a mapping (an empty file is an empty mapping)."""
    raw = parse_yaml(read_text(path, what, error), path, error)
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise error(f"{path}: expected a mapping (key: value) at the top level, got {type(raw).__name__}")
    return raw


def validate(model: type[M], raw: Any, source: str | Path, error: ErrorType) -> M:
    """`model.model_validate(raw)` with the checks of the files it names (`checked_on_load`), a
    ValidationError turned into one line `source: key: problem`."""
    try:
        return model.model_validate(raw, context={_ON_LOAD: True})
    except ValidationError as exc:
        raise error(f"{source}: {format_validation_error(exc, model)}") from None


def load_model(model: type[M], path: Path, what: str, error: ErrorType) -> M:
    return validate(model, load_yaml_mapping(path, what, error), path, error)



def checked_on_load(check: Callable[[Any], object]) -> AfterValidator:
    """A field check that reads the file a value names (a drive cycle, a parameter set; it raises
    ValueError): run when a config is loaded (`validate`), so that a bad name is refused under its key
    before anything is written, but not when a loaded config is validated again (sent to a worker
    process, copied with changes), where its files were checked already."""

    def run(value: Any, info: ValidationInfo) -> Any:
        if info.context and info.context.get(_ON_LOAD):
            check(value)
        return value

    return AfterValidator(run)


def validated_as(model: Callable[[], type[BaseModel]]) -> AfterValidator:
    """For a field kept as a plain dict of another model's fields (e.g. the experiment's `agent:`):
    validates it as that model, so its errors carry the field's key path and unknown keys get
    suggestions from that model's fields. `model` returns the model class when first needed, so
    that a heavy package is imported only then."""

    def check(value: Any) -> Any:
        model().model_validate(value)
        return value

    check.model = model  # type: ignore[attr-defined]  # read by _submodel for suggestions
    return AfterValidator(check)


def format_validation_error(exc: ValidationError, model: type[BaseModel] | None = None) -> str:
    """One line: `key.path: problem` per problem (the first few), e.g. `campaign.masses_kg[0]: Input
    should be greater than 0 (got -5000.0)`; an unknown key names the closest allowed one."""
    parts: list[str] = []
    for err in exc.errors():
        loc = tuple(err["loc"])
        part = f"{_key(loc)}: {_problem(err, model, loc)}"
        if part not in parts:
            parts.append(part)
    more = len(parts) - _MAX_PROBLEMS
    return "; ".join(parts[:_MAX_PROBLEMS]) + (f"; and {more} more" if more > 0 else "")


def _key(loc: tuple) -> str:
    key = ""
    for p in loc:
        key += f"[{p}]" if isinstance(p, int) else (f".{p}" if key else str(p))
    return key or "<top level>"


def _problem(err: dict, model: type[BaseModel] | None, loc: tuple) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        allowed = _allowed_keys(model, loc[:-1])
        if not allowed:
            return "unknown key"
        close = difflib.get_close_matches(str(loc[-1]), allowed, n=1, cutoff=0.6)
        if close:
            return f"unknown key; did you mean {close[0]!r}?"
        return f"unknown key; expected one of {', '.join(allowed)}"
    if kind == "missing":
        return "required key missing"
    for prefix in ("Value error, ", "Assertion failed, "):
        msg = msg.removeprefix(prefix)
    value = err.get("input")
    if kind not in ("value_error", "assertion_error") and isinstance(value, bool | int | float | str) \
            and len(repr(value)) <= 40:
        msg += f" (got {value!r})"
    return msg


def _allowed_keys(model: type[BaseModel] | None, loc: tuple) -> list[str]:
    for p in loc:
        if model is None:
            return []
        if isinstance(p, int):
            continue
        field = model.model_fields.get(str(p))
        model = _submodel(field.annotation, field.metadata) if field is not None else None
    return list(model.model_fields) if model is not None else []


def _submodel(annotation: Any, metadata: list) -> type[BaseModel] | None:
    """The model that a field's values (or its list's or tuple's items) are validated as."""
    for m in metadata:
        inner = getattr(getattr(m, "func", None), "model", None)
        if inner is not None:
            return inner()
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (list, tuple, types.UnionType, typing.Union):
        for arg in typing.get_args(annotation):
            found = _submodel(arg, [])
            if found is not None:
                return found
    return None
