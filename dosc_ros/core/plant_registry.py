"""Plants by reference: the ``plant`` parameter names a plant the Python way.

A reference is one of

- ``module:attribute`` (the syntax of Python entry points; the module found on
  ``sys.path`` or in the current directory): the attribute (dotted names
  allowed) of an importable module, either a factory ``factory(x0=..., coefficients=...)
  -> StrictFeedbackPlant`` or a ready :class:`~.plants.StrictFeedbackPlant`;
- the name of an entry point in the group ``dosc_ros.plants`` of an installed
  distribution (``entry_points={"dosc_ros.plants": ["my-arm = my_pkg.arm:my_arm"]}``);
  the built-ins (``example1``, ``example2``, ``example2-shifted-disturbance``) are declared
  there by this package, with :data:`~.plants.PLANTS` as the fallback of a checkout that
  is not installed.

A reference is resolved (imported) once per process and the result, or the reason it
failed, cached. Every failure is one line starting ``plant:`` (:class:`PlantReferenceError`).
"""

from __future__ import annotations

import importlib
import os
import sys
from importlib.metadata import entry_points

from .plants import PLANTS, StrictFeedbackPlant

#: The entry-point group of installed plants.
GROUP = "dosc_ros.plants"


class PlantReferenceError(ValueError):
    """A ``plant`` reference that cannot give a plant; the message is one line."""

    def __init__(self, message: str):
        super().__init__(f"plant: {message}")
        self.reason = message


_RESOLVED: dict[str, object] = {}     # reference -> factory / plant, or PlantReferenceError
_NOMINAL: dict[str, object] = {}      # reference -> its plant built without options, or error


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _with_working_directory() -> None:
    """Put the current directory on ``sys.path`` (once), as ``python -m`` does and as
    ``uvicorn module:app`` does: ``dosc-ros`` (a console script), its node processes and
    its Dask workers then all find a user's module in the folder they are run from."""
    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.insert(0, here)


def installed_plants() -> dict:
    """The entry points of the group ``dosc_ros.plants``, by name (the first of a name)."""
    found: dict = {}
    for point in entry_points(group=GROUP):
        found.setdefault(point.name, point)
    return found


def known_names() -> list[str]:
    """The plant names a reference without ``:`` may take: installed and built-in."""
    return sorted(set(installed_plants()) | set(PLANTS))


def _load(reference: str):
    if not isinstance(reference, str) or not reference.strip():
        raise PlantReferenceError(f"expected a plant name or module:attribute, got "
                                  f"{reference!r}")
    if ":" in reference:
        module_name, _, attribute = reference.partition(":")
        if not module_name or not attribute:
            raise PlantReferenceError(f"{reference!r} is not module:attribute")
        _with_working_directory()
        try:
            target = importlib.import_module(module_name)
        except Exception as exc:  # noqa: BLE001 - any failure of the user's import is one line
            raise PlantReferenceError(f"cannot import module {module_name!r} of {reference!r} "
                                      f"({_one_line(exc)})") from None
        for part in attribute.split("."):
            if not hasattr(target, part):
                raise PlantReferenceError(f"module {module_name!r} has no attribute "
                                          f"{attribute!r} ({reference!r})")
            target = getattr(target, part)
        return target
    point = installed_plants().get(reference)
    if point is not None:
        try:
            return point.load()
        except Exception as exc:  # noqa: BLE001 - a broken entry point is one line
            raise PlantReferenceError(f"cannot load entry point {reference!r} = "
                                      f"{point.value!r} of group {GROUP} "
                                      f"({_one_line(exc)})") from None
    if reference in PLANTS:
        return PLANTS[reference]
    raise PlantReferenceError(f"unknown plant {reference!r}; known: {known_names()} or "
                              "module:attribute")


def resolve(reference: str):
    """The factory (or ready plant) ``reference`` names, imported once and cached.

    Raises
    ------
    PlantReferenceError
        One line: a module that does not import, a missing attribute, an unknown name, or
        an attribute that is neither callable nor a plant.
    """
    cached = _RESOLVED.get(reference)
    if cached is None:
        try:
            cached = _load(reference)
            if not (callable(cached) or isinstance(cached, StrictFeedbackPlant)):
                raise PlantReferenceError(f"{reference!r} is a {type(cached).__name__}, "
                                          "neither a plant factory nor a StrictFeedbackPlant")
        except PlantReferenceError as exc:
            cached = exc
        _RESOLVED[reference] = cached
    if isinstance(cached, PlantReferenceError):
        raise cached
    return cached


def make_plant(reference: str, x0=None, coefficients=None) -> StrictFeedbackPlant:
    """The plant ``reference`` names, with ``x0`` and ``coefficients`` when given.

    A factory is called with the keyword options it is given (``x0`` as a tuple,
    ``coefficients`` as a list, each only when set); a ready plant takes ``x0`` (a copy
    started there) and no coefficients.

    Raises
    ------
    PlantReferenceError
        One line: :func:`resolve`'s failures, a factory that raises, or a result that is
        not a :class:`~.plants.StrictFeedbackPlant`.
    """
    target = resolve(reference)
    if isinstance(target, StrictFeedbackPlant):
        if coefficients:
            raise PlantReferenceError(f"{reference!r} is a ready plant, it takes no "
                                      "plant_coefficients (name a factory instead)")
        plant = target
        if x0 is not None and [float(v) for v in x0] != plant.x0:
            try:
                plant = plant.with_x0(x0)
            except ValueError as exc:
                raise PlantReferenceError(f"{reference!r}: {_one_line(exc)}") from None
        return plant
    options: dict = {}
    if x0 is not None:
        options["x0"] = tuple(x0)
    if coefficients:
        options["coefficients"] = list(coefficients)
    try:
        plant = target(**options)
    except Exception as exc:  # noqa: BLE001 - the user's factory failing is one line
        raise PlantReferenceError(f"the factory {reference!r} raised {_one_line(exc)}") \
            from None
    if not isinstance(plant, StrictFeedbackPlant):
        raise PlantReferenceError(f"the factory {reference!r} returned a "
                                  f"{type(plant).__name__}, not a StrictFeedbackPlant")
    return plant


def nominal_plant(reference: str) -> StrictFeedbackPlant:
    """The plant ``reference`` names with its own x0 and nominal coefficients, cached: what
    the parameter rules read (its order ``n``, declared coefficients and basis)."""
    cached = _NOMINAL.get(reference)
    if cached is None:
        try:
            cached = make_plant(reference)
        except PlantReferenceError as exc:
            cached = exc
        _NOMINAL[reference] = cached
    if isinstance(cached, PlantReferenceError):
        raise cached
    return cached


def declared_coefficients(reference: str) -> dict[str, float]:
    """The coefficients the plant ``reference`` declares: name -> nominal value, in order
    (empty for a plant that takes none or a reference that does not resolve)."""
    try:
        plant = nominal_plant(reference)
    except PlantReferenceError:
        return {}
    return {c.name: c.nominal for c in plant.coefficients}
