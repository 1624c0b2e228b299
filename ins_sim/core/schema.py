"""Input schemas: the pydantic base of every input table, its constrained types and messages.

Motion specs, sensor configurations and physics-gyro parameters are frozen pydantic models on
:class:`Schema`. A mistake raises :class:`SchemaError` (a ``ValueError``), one line per
mistake, naming the place (file, segment), the field path (``gyro.y.natural_frequency_hz``),
the value as given and the rule (``allowed range is [50, 5000]``)::

    [<where>: ]<field> = <value> is not allowed: <rule>
    [<where>: ]missing required field <field>
    [<where>: ]<rule>                               (a rule between fields)

A subclass may word the first two lines its own way (:attr:`SchemaError.VALUE`,
:attr:`SchemaError.MISSING`). Nothing is clipped or guessed.

The constrained types are metadata for ``Annotated``, so a range is written once and shared by
every field of the same quantity: ``Annotated[float, Range(50.0, 5000.0)]`` accepts int or
float (not bool, not strings), finite and inside the range; ``Annotated[int, Range(1, 5000)]``
an integer; :class:`Vector` a list of ``n`` such numbers; :class:`Choice` one of some
strings. :func:`ranges` collects the ranges of a model's fields.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Self

from pydantic import BaseModel, ConfigDict, GetCoreSchemaHandler, Strict, ValidationError, model_validator
from pydantic_core import ErrorDetails, PydanticCustomError, core_schema

Loc = tuple[str | int, ...]
#: ``loc -> (where, field)``: the place and the field path of an error location.
Locate = Callable[[Loc], tuple[str, str]]

_ERROR_TYPE = "schema"
_INPUT = object()  # the value of an error is the validator's input
_NO_VALUE = object()  # an error of a rule between fields has no single value
#: The rule of each pydantic error type our constrained types leave to pydantic.
_PYDANTIC_RULES = {
    "model_type": "expected a table",
    "model_attributes_type": "expected a table",
    "dict_type": "expected a table",
    "tuple_type": "expected a list",
    "list_type": "expected a list",
    "string_type": "expected a string",
    "bool_type": "expected a bool (true or false)",
}


class SchemaError(ValueError):
    """An input table is invalid; each line names where, which field, the value and the rule."""

    #: A value that breaks ``rule``; a value of a whole table reads ``"{rule}, got {value!r}"``.
    VALUE: ClassVar[str] = "{field} = {value!r} is not allowed: {rule}"
    MISSING: ClassVar[str] = "missing required field {field}"

    @classmethod
    def at(cls, rule: str, *, where: str = "", field: str = "", value: Any = _NO_VALUE) -> Self:
        """One mistake: ``value`` of ``field`` (at ``where``) breaks ``rule``; without a value,
        a rule between fields."""
        text = rule
        if value is not _NO_VALUE:
            text = cls.VALUE.format(field=field, value=value, rule=rule) if field else f"{rule}, got {value!r}"
        return cls(f"{where}: {text}" if where else text)

    @classmethod
    def from_validation_error(cls, exc: ValidationError, locate: Locate) -> Self:
        """The pydantic errors of ``exc`` in this wording, ``locate`` naming each place."""
        return cls("\n".join(str(cls._from_details(err, locate)) for err in exc.errors()))

    @classmethod
    def _from_details(cls, err: ErrorDetails, locate: Locate) -> Self:
        kind, ctx, value = err["type"], err.get("ctx", {}), err["input"]
        loc: Loc = tuple(err["loc"])
        if kind == _ERROR_TYPE:
            loc += tuple(ctx["loc"])
            value = value if ctx["value"] is _INPUT else ctx["value"]
            rule = ctx["rule"]
        elif kind == "union_tag_invalid":
            loc += (ctx["discriminator"].strip("'"),)
            value, rule = ctx["tag"], f"must be one of {ctx['expected_tags']}"
        elif kind in ("missing", "union_tag_not_found"):
            if kind == "union_tag_not_found":
                loc += (ctx["discriminator"].strip("'"),)
            where, field = locate(loc)
            return cls.at(cls.MISSING.format(field=field), where=where)
        else:
            rule = _PYDANTIC_RULES.get(kind, err["msg"])
        where, field = locate(loc)
        return cls.at(rule, where=where, field=field, value=value)


def field_error(rule: str, *, loc: Loc = (), value: Any = _INPUT) -> PydanticCustomError:
    """An error of one value, raised in a validator; ``loc`` is relative to the validated
    object, ``value`` defaults to the validator's input."""
    return PydanticCustomError(_ERROR_TYPE, "{rule}", {"rule": rule, "loc": loc, "value": value})


def table_error(rule: str, *, loc: Loc = ()) -> PydanticCustomError:
    """An error of a rule between fields (no single value), raised in a model validator."""
    return PydanticCustomError(_ERROR_TYPE, "{rule}", {"rule": rule, "loc": loc, "value": _NO_VALUE})


def dotted(loc: Loc) -> str:
    """``("calibration", "aiding", 0, "sigma_m")`` -> ``"calibration.aiding[0].sigma_m"``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f"{'.' if out else ''}{part}"
    return out


def _format(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


@dataclass(frozen=True)
class Range:
    """Allowed interval of a number: ``[lo, hi]``, open at an end if asked. As ``Annotated``
    metadata on ``float`` it accepts int or float and gives a float, on ``int`` an int; bool,
    strings, NaN and inf are refused with the range in the message."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def __str__(self) -> str:
        lo = "(" if self.lo_open or self.lo == -math.inf else "["
        hi = ")" if self.hi_open or self.hi == math.inf else "]"
        return f"{lo}{_format(self.lo)}, {_format(self.hi)}{hi}"

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.lo) or math.isfinite(self.hi)

    def contains(self, x: float) -> bool:
        return (x > self.lo if self.lo_open else x >= self.lo) and (x < self.hi if self.hi_open else x <= self.hi)

    def scaled(self, factor: float) -> Range:
        """The same interval in other units (``factor`` > 0 converts a value to them)."""
        return Range(self.lo * factor, self.hi * factor, self.lo_open, self.hi_open)

    def check(self, value: Any, integer: bool = False) -> float:
        """``value`` as a float (or int if ``integer``), or a :func:`field_error`."""
        within = f" in {self}" if self.bounded else ""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise field_error(f"expected {'an integer' if integer else 'a number'}{within}")
        if integer and not isinstance(value, int):
            raise field_error(f"expected an integer{within}")
        if not math.isfinite(value):
            raise field_error(f"must be finite (no NaN or inf){'; allowed range is ' + str(self) if within else ''}")
        if not self.contains(value):
            raise field_error(f"allowed range is {self}")
        return value if integer else float(value)

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        integer = source is int
        return core_schema.no_info_plain_validator_function(lambda v: self.check(v, integer))


#: Any finite number.
FINITE = Range(-math.inf, math.inf)


@dataclass(frozen=True)
class Vector:
    """``n`` numbers, each in ``element``, given as a list (TOML array) or tuple; validated
    into a tuple, an element's error located at its index (``lever_arm_m[1]``)."""

    n: int
    element: Range = FINITE

    def _shape(self, value: Any) -> Any:
        if not isinstance(value, list | tuple) or len(value) != self.n:
            each = f", each in {self.element}" if self.element.bounded else ""
            raise field_error(f"expected a list of {self.n} numbers{each}")
        return value

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        item = core_schema.no_info_plain_validator_function(self.element.check)
        return core_schema.no_info_before_validator_function(self._shape, core_schema.tuple_schema([item] * self.n))


@dataclass(frozen=True)
class Choice:
    """One of ``values`` (strings)."""

    values: tuple[str, ...]

    def check(self, value: Any) -> str:
        if not isinstance(value, str) or value not in self.values:
            raise field_error(f"must be one of {self.values}")
        return value

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        return core_schema.no_info_plain_validator_function(self.check)


Vector3 = Annotated[tuple[float, float, float], Vector(3)]
Text = Annotated[str, Strict()]


def ranges(model: type[BaseModel]) -> dict[str, Range]:
    """The :class:`Range` of each numeric field of ``model`` (of each element for a vector)."""
    out = {}
    for name, info in model.model_fields.items():
        for meta in info.metadata:
            if isinstance(meta, Range | Vector):
                out[name] = meta if isinstance(meta, Range) else meta.element
    return out


class Schema(BaseModel):
    """Base of the input tables: frozen, unknown keys refused (listing the allowed ones),
    errors raised as :attr:`error` in the project's format. Keyword construction validates
    like :meth:`parse`; :meth:`replace` is a validated copy with some fields changed."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    error: ClassVar[type[SchemaError]] = SchemaError

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise self.error.from_validation_error(exc, lambda loc: type(self)._locate(loc, {})) from None

    # Only the error translation differs from BaseModel.__init__: a table nested in another is
    # validated by pydantic directly (the outer table reports), not through this __init__.
    __init__.__pydantic_base_init__ = True  # type: ignore[attr-defined]

    @classmethod
    def parse(cls, data: Any, context: Mapping[str, Any] | None = None) -> Self:
        """Validate ``data`` (a mapping, e.g. read from TOML); ``context`` reaches the validators."""
        ctx = dict(context or {})
        try:
            return cls.model_validate(data, context=ctx)
        except ValidationError as exc:
            raise cls.error.from_validation_error(exc, lambda loc: cls._locate(loc, ctx)) from None

    @classmethod
    def _locate(cls, loc: Loc, context: Mapping[str, Any]) -> tuple[str, str]:
        """Place and field path of an error location (default: no place, the dotted path)."""
        return "", dotted(loc)

    def replace(self, **changes: Any) -> Self:
        """A copy with ``changes`` (by field name), validated."""
        return type(self)(**{**dict(self), **changes})

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, Mapping):
            allowed = {info.alias or name for name, info in cls.model_fields.items()}
            for key, value in data.items():
                if key not in allowed:
                    raise field_error(f"unknown key; allowed keys are {sorted(allowed)}", loc=(key,), value=value)
        return data
