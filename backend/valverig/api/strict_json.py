"""Strict JSON bodies: a route's JSON body is validated in pydantic's *strict JSON mode*.

A number must be a JSON number (``"7000"`` is refused), an integer field refuses ``true`` and
``1.0``; what JSON naturally carries stays accepted (an integer for a float field, ISO 8601
text for dates and times, strings for enumerations). FastAPI validates a parsed body as
Python objects, where ``strict=True`` would refuse ISO dates and strings for enumerations,
so the body is validated again as the JSON it came as: :func:`strict_json_endpoint` gives
each JSON body parameter of an endpoint a pydantic ``WrapValidator`` (:class:`StrictJSON`)
that serialises the parsed value back to JSON and validates it with
``TypeAdapter.validate_json(..., strict=True)``.

Being part of the parameter's type, the check is FastAPI's own body validation: its errors
are reported with those of the query, path and headers, after the dependencies ran, and the
endpoint receives the strictly validated value. A wrap validator documents the type it
wraps, so the OpenAPI schema is unchanged. Form fields and files stay lax (text by nature).
"""

from __future__ import annotations

import functools
import inspect
import typing
import weakref
from collections.abc import Callable, Iterator
from typing import Annotated, Any

import pydantic_core
from fastapi import params
from fastapi.dependencies.models import Dependant
from fastapi.dependencies.utils import get_dependant
from pydantic import TypeAdapter, ValidationError, WrapValidator

# pydantic's JSON parser nests at most this deep (its own recursion limit)
MAX_JSON_DEPTH = 200

# the wrappers made here: a FastAPI that copies routes when including them builds the route
# class again with the wrapper as its endpoint, which is not wrapped twice
_STRICT_ENDPOINTS: weakref.WeakSet[Callable[..., Any]] = weakref.WeakSet()


def _unreadable(text: bool) -> pydantic_core.PydanticCustomError:
    what = ("a string is not valid Unicode (a lone surrogate escape such as \\ud800)" if text
            else f"the JSON is nested too deeply (at most {MAX_JSON_DEPTH} levels)")
    return pydantic_core.PydanticCustomError("json_invalid", "JSON decode error: {error}",
                                             {"error": what})


class StrictJSON:
    """The wrap validator of one body parameter: ``annotation`` (the parameter's type with
    its constraints) validated in strict JSON mode instead of FastAPI's lax Python mode."""

    def __init__(self, annotation: Any) -> None:
        self.annotation = annotation
        self._adapter: TypeAdapter[Any] | None = None

    @property
    def adapter(self) -> TypeAdapter[Any]:
        # built on first use: the models' forward references are resolved by then
        if self._adapter is None:
            self._adapter = TypeAdapter(self.annotation)
        return self._adapter

    def __call__(self, value: Any, handler: Callable[[Any], Any]) -> Any:
        if isinstance(value, bytes | bytearray):  # not JSON (another content type)
            return handler(value)
        try:
            raw = pydantic_core.to_json(value)
        except pydantic_core.PydanticSerializationError as err:
            raise _unreadable("surrogate" in str(err)) from None
        try:
            return self.adapter.validate_json(raw, strict=True)
        except ValidationError as exc:
            if any(e["type"] == "json_invalid" for e in exc.errors()):  # its recursion limit
                raise _unreadable(False) from None
            raise  # pydantic reports the inner errors at their own locations


def _dependants(dependant: Dependant) -> Iterator[Dependant]:
    yield dependant
    for d in dependant.dependencies:
        yield from _dependants(d)


def _json_bodies(dependant: Dependant) -> list[Any]:
    return [f for f in dependant.body_params
            if not isinstance(f.field_info, params.Form | params.File)]


def strict_json_endpoint(path: str, endpoint: Callable[..., Any]) -> Callable[..., Any]:
    """``endpoint``, or a wrapper of it whose JSON body parameters are validated in strict
    JSON mode (the same name, docstring, parameters and return type otherwise).

    A JSON body must be a parameter of the endpoint itself, and the endpoint no stream: a
    dependency declaring one, or a streaming endpoint taking one, is refused (TypeError)
    rather than silently validated in lax mode."""
    if endpoint in _STRICT_ENDPOINTS:
        return endpoint
    dependant = get_dependant(path=path, call=endpoint)
    for sub in dependant.dependencies:
        for d in _dependants(sub):
            if _json_bodies(d):
                raise TypeError(f"{path}: the dependency {d.call!r} reads a JSON body; "
                                "declare JSON bodies as parameters of the endpoint")
    bodies = {f.name: f for f in _json_bodies(dependant)}
    if not bodies:
        return endpoint
    if inspect.isgeneratorfunction(endpoint) or inspect.isasyncgenfunction(endpoint):
        # a stream's wrapper would hide that it is one (FastAPI looks at the function)
        raise TypeError(f"{path}: a streaming endpoint cannot take a JSON body")
    hints = typing.get_type_hints(endpoint, include_extras=True)
    signature = inspect.signature(endpoint)
    parameters = []
    for p in signature.parameters.values():
        hint = hints.get(p.name, p.annotation)
        if p.name in bodies:
            info = bodies[p.name].field_info
            # what FastAPI validates (the type and its constraints), without FastAPI's own
            # attributes (alias, embedding, documentation)
            strict = StrictJSON(Annotated[(info.annotation, *info.metadata)]
                                if info.metadata else info.annotation)
            hint = Annotated[hint, WrapValidator(strict)]
        parameters.append(p.replace(annotation=hint))
    returns = hints.get("return", signature.return_annotation)

    if inspect.iscoroutinefunction(endpoint):
        @functools.wraps(endpoint)
        async def strict_endpoint(*args: Any, **kwargs: Any) -> Any:
            return await endpoint(*args, **kwargs)
    else:
        @functools.wraps(endpoint)
        def strict_endpoint(*args: Any, **kwargs: Any) -> Any:
            return endpoint(*args, **kwargs)

    # FastAPI reads the parameters from the signature (inspect honours __signature__)
    strict_endpoint.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=parameters, return_annotation=returns)
    _STRICT_ENDPOINTS.add(strict_endpoint)
    return strict_endpoint
