"""The Python API: :func:`build` and :func:`fit`, one call each, as ``thickwall build`` and ``fit`` run them.

::

    import thickwall
    wall = thickwall.build("bladder.nii.gz", thickness=3.5, layers=2, label=1)
    wall.write("wall.inp")          # format by extension: .vtu .inp .msh .feb
    wall.report["thickness"]        # the dict ``thickwall build`` writes as report.json
    mesh = wall.to_meshio()

    surface = thickwall.fit(points)             # an (n, 3) array, a path or a meshio mesh
    xyz = surface.evaluate([0.1, 0.2], [0.5, 0.5])
    quads = surface.sample(2.0)                 # all-quad outer surface, 2 mm edges

The command line calls these same functions (:mod:`thickwall.cli.build` reads its
arguments into :func:`build`'s keywords and writes the files), so both give the same wall.

:func:`build`'s own keywords are named as the command line's options (``layer_fractions``,
``layer_names``, ``fibre_angles``, ``path`` for ``--path``, taken as the pipeline's ``route``,
``allow_invalid`` ...) and checked before any work: a value of the wrong type is an
:class:`~thickwall.errors.InputError`, as the command line would refuse it. Other keyword
options pass through by name to the pipeline step that takes them:
:func:`thickwall.io.read` (``label``, ``largest``), :func:`thickwall.pipeline.prepare`
(``topology``, ``seed``, ``largest``), :func:`thickwall.pipeline.fit_stage` (``spacing``)
and :func:`thickwall.pipeline.build_wall` (``method``, ``options``, ``gap``, ...). A step
that grows a parameter gets it from here without a change; a keyword no step takes is
an :class:`~thickwall.errors.InputError`.

A wall is refused with :class:`~thickwall.errors.InvalidWallError` (the command line's
exit code 3) when it has an inverted, degenerate or overlapping cell, or when it is too
thin to be the wall asked for: under :data:`MIN_SHARE_ON_TARGET` of its inner nodes within
10 % of their own target thickness (the target after capping where the lumen is narrow, so
a legitimately capped organ passes). ``allow_invalid=True`` returns it anyway, its
problems listed in ``report["problems"]``.
"""

from __future__ import annotations

import inspect
import logging
import numbers
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import __version__, io
from .errors import FieldSizeError, FitError, GeometryError, InputError, InvalidWallError
from .mesh import Cloud, HexMesh, QuadSurface, TriangleSurface
from .pipeline import FitStage, Wall, build_wall, check_wall_options, fit_stage, prepare
from .pipeline.walls import gap_asked
from .pipeline.stages import on_remesh_path
from .pipeline.summary import FIT_ERROR, REMESH_DISTANCE, fit_error_at_nodes, fit_summary
from .pipeline.acceptance import MIN_SCALED_JACOBIAN, MIN_SHARE_ON_TARGET, REMESH_ERROR, better_wall, \
    cap_reason, method_reason, rank, remesh_source, retried_wall, wall_problems
from .wall.layers import LayerSpec, layer_spec, parse_list
from .wall.offset import GeometricOptions

__all__ = ["build", "fit", "Build", "Fit", "fit_summary", "fit_error_at_nodes", "wall_problems", "check_spacing",
           "check_length", "layers_of", "write_html", "FIT_ERROR", "REMESH_DISTANCE", "MIN_SHARE_ON_TARGET",
           "DEFAULT_SPACING", "MIN_SCALED_JACOBIAN", "REMESH_ERROR", "compile_notice"]

log = logging.getLogger(__name__)

#: The outer quads' edge (mm) when none is given.
DEFAULT_SPACING = 2.0
_FIRST_PARAMETER = {"data", "prepared", "stage", "path", "progress"}


# ----------------------------------------------------------------------------- results

@dataclass(frozen=True)
class Fit:
    """A fitted organ: the closed B-spline and the outer quad surface sampled from it.

    Attributes
    ----------
    stage : thickwall.pipeline.FitStage
        Everything the fit kept (points, weights, residuals, the reference triangulation).
    report : dict
        The ``fit`` part of report.json (:func:`fit_summary`).
    """

    stage: FitStage
    report: dict

    @property
    def surface(self):
        """The :class:`~thickwall.surface.bspline.BSplineSurface`."""
        return self.stage.surface

    @property
    def outer(self) -> QuadSurface:
        """The outer quad surface at the fit's spacing."""
        return self.stage.outer

    def evaluate(self, u, v) -> np.ndarray:
        """Points of the surface at parameters ``u, v`` ((k,) arrays in [0, 1]): (k, 3) array."""
        return self.surface.evaluate(np.atleast_1d(np.asarray(u, dtype=float)),
                                     np.atleast_1d(np.asarray(v, dtype=float)))

    def sample(self, spacing: float) -> QuadSurface:
        """The all-quad surface with edges of about ``spacing`` mm (O-grid patches at the poles)."""
        from .surface.sample import sample_quads
        check_spacing(spacing)
        return sample_quads(self.surface, spacing)

    def write(self, path) -> Path:
        """``.json``: the B-spline (``BSplineSurface.load`` reads it); ``.vtu``: the outer quads."""
        path = Path(path)
        if path.suffix.lower() == ".json":
            return self.surface.save(path)
        if path.suffix.lower() == ".vtu":
            from .export import write_surface_vtu
            return write_surface_vtu(path, self.outer)
        raise InputError(f"{path}: a fit is written as .json (the B-spline) or .vtu (the outer quads)")


@dataclass(frozen=True)
class Build:
    """A thick wall built by :func:`build`.

    Attributes
    ----------
    fit : Fit
    wall : thickwall.pipeline.Wall
        Inner surface, hexahedra, measured and target thickness.
    report : dict
        What ``thickwall build`` writes as report.json (less its file list).
    """

    fit: Fit
    wall: Wall
    report: dict

    @property
    def mesh(self) -> HexMesh:
        return self.wall.mesh

    @property
    def inner(self) -> QuadSurface:
        return self.wall.inner

    @property
    def problems(self) -> list[str]:
        """Why the wall is not the one asked for (empty for a good wall)."""
        return list(self.report["problems"])

    def write(self, path, **options) -> Path:
        """Write the hexahedra by extension (.vtu .inp .msh .feb), as ``--export`` does."""
        from .export import write
        return write(path, self.mesh, **options)

    def to_meshio(self):
        """The hexahedra as a :class:`meshio.Mesh`, with the cell data of wall.vtu."""
        from .export import to_meshio
        return to_meshio(self.mesh)

    def write_report(self, directory, title: str | None = None, plotly_js: str | None = None) -> Path:
        """``report.html`` (interactive 3D view and printable PNGs) into ``directory``, made if missing.

        ``plotly_js``: where the page loads plotly.js from instead of inlining it
        (:func:`thickwall.report.write_report`; ``thickwall batch`` shares one copy).
        """
        directory = Path(directory)
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(f"cannot make the report folder {directory}: {err.strerror or err}") from None
        return write_html(directory, self.fit.stage, {self.wall.method: self.wall}, self.wall.method,
                          {"fit": self.report["fit"], "wall": self.report["wall"]}, self.problems, title, plotly_js)


# ----------------------------------------------------------------------------- input

def _as_data(source, read_options: dict):
    """A Cloud or TriangleSurface from a path, an (n, 3) array, a meshio mesh or a thickwall mesh."""
    if isinstance(source, (str, os.PathLike)):
        read_options.setdefault("largest", False)
        return io.read(Path(source), **read_options), str(source)
    if read_options:
        raise InputError(f"{', '.join(read_options)} only appl{'ies' if len(read_options) == 1 else 'y'} "
                         "to files read from a path")
    if isinstance(source, (Cloud, TriangleSurface)):
        return source, type(source).__name__
    if hasattr(source, "points") and hasattr(source, "cells_dict"):  # a meshio.Mesh
        cells = source.cells_dict
        triangles = [np.asarray(cells["triangle"])] if "triangle" in cells else []
        if "quad" in cells:
            quads = np.asarray(cells["quad"])
            triangles += [quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]
        points = np.asarray(source.points, dtype=float)[:, :3]
        if triangles:
            return TriangleSurface(points, np.concatenate(triangles)), "meshio mesh"
        return Cloud(points), "meshio mesh (points)"
    array = np.asarray(source, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"expected a path, an (n, 3) array of points or a meshio mesh, got shape {array.shape}")
    return Cloud(array), f"array {array.shape}"


def _route(options: dict, *steps, own=()) -> list[dict]:
    """Split keyword ``options`` among ``steps`` by their parameter names (a name may go to several).

    ``own``: the caller's own keywords, listed with the steps' when an option is unknown.
    """
    names = [set(inspect.signature(step).parameters) - _FIRST_PARAMETER for step in steps]
    parts = [{} for _ in steps]
    for key, value in options.items():
        takers = [part for part, accepted in zip(parts, names) if key in accepted]
        if not takers:
            known = sorted(set().union(*names, own, ["path"]))
            raise InputError(f"unknown option {key!r}; the options are {', '.join(known)}")
        for part in takers:
            part[key] = value
    return parts


def _own_keywords(function) -> set:
    """The keywords ``function`` takes itself (not its source, nor what it passes on)."""
    return {name for name, p in inspect.signature(function).parameters.items()
            if name != "source" and p.kind is not inspect.Parameter.VAR_KEYWORD}


def _path_alias(options: dict) -> dict:
    """``path=`` (the command line's ``--path``) as the pipeline's ``route=``."""
    if "path" in options:
        if "route" in options:
            raise InputError("give path= or route= (the same option), not both")
        options = {**options, "route": options["path"]}
        del options["path"]
    return options


def check_length(value, name: str) -> float:
    """``value`` as a float; InputError unless it is a real number (a list, a string or a bool is not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a number (a length in mm), got {value!r}")
    return float(value)


def check_spacing(spacing: float) -> None:
    """InputError unless ``spacing`` is a positive finite length (mm)."""
    if not np.isfinite(check_length(spacing, "--spacing")) or spacing <= 0:
        raise InputError(f"--spacing must be a positive length in mm, got {spacing}")


def layers_of(layers, layer_fractions=None, layer_names=None, fibre_angles=None) -> LayerSpec:
    """The :class:`~thickwall.wall.layers.LayerSpec` of :func:`build`'s layer keywords, checked before any work.

    Parameters
    ----------
    layers : int or LayerSpec
    layer_fractions, layer_names : sequence or comma-separated str, optional
        As ``--layer-fractions`` and ``--layer-names``; only with a layer count.
    fibre_angles : sequence of float, optional
        Checked to be one per layer.

    Raises
    ------
    InputError
        Fractions, names or angles that are not one per layer or not what a layer takes.
    GeometryError
        A layer count that is not an integer from 1 to ``MAX_LAYERS``.
    """
    fractions = _listed(layer_fractions, "layer_fractions", float)
    names = _listed(layer_names, "layer_names", str)
    if isinstance(layers, LayerSpec):
        if fractions or names:
            raise InputError("give layer_fractions= and layer_names= with a layer count, not with a LayerSpec")
        spec = layers
    else:
        spec = layer_spec(layers, fractions or None, names)
    angles = _listed(fibre_angles, "fibre_angles", float)
    if angles and len(angles) != spec.count:
        raise InputError(f"fibre angles: {len(angles)} given for {spec.count} layers (one per layer)")
    return spec


def _listed(values, name: str, convert) -> tuple:
    """A list option as a tuple: a sequence, or comma-separated text as the command line gives it."""
    if values is None:
        return ()
    if isinstance(values, str):
        return parse_list(values, name, convert)
    try:
        return tuple(convert(v) for v in np.asarray(values, dtype=object).ravel())
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a list of {'names' if convert is str else 'numbers'}, "
                         f"got {values!r}") from None


# ----------------------------------------------------------------------------- fit

def fit(source, *, spacing: float = 2.0, progress=None, **options) -> Fit:
    """Fit a closed (or cut) B-spline to an organ and sample its outer quad surface.

    Parameters
    ----------
    source : str, Path, (n, 3) float array, meshio.Mesh, Cloud or TriangleSurface
        A point cloud, surface or label volume file (as ``thickwall fit`` reads), points,
        or a surface.
    spacing : float
        Edge length of the outer quads (mm).
    progress : callable(step, total, message), optional
    **options
        ``label``, ``largest``, ``topology`` ("sphere" or "cylinder"), ``seed``, ``path``
        ("auto", "bspline" or "remesh": the command line's ``--path``, also taken as
        ``route``), or any parameter of :func:`thickwall.io.read`,
        :func:`~thickwall.pipeline.prepare`, :func:`~thickwall.pipeline.fit_stage`.

    Returns
    -------
    Fit

    Raises
    ------
    InputError, GeometryError, FitError
    """
    return _fit(source, spacing, progress, _path_alias(options), (), own=_own_keywords(fit))[0]


def _fit(source, spacing, progress, options: dict, later: tuple, again=None, own=(), stages=None):
    """Read, prepare and fit ``source``; ``again``: the (Prepared, description) of an earlier
    call on the same source, fitted anew at this spacing without reading it again; ``own``:
    the caller's keywords (named when an option is unknown); ``stages``: a dict of the fits
    made so far in this build, by input and spacing, reused where the same is asked again."""
    check_spacing(spacing)
    read_options, prepare_options, fit_options, *rest = _route(options, io.read, prepare, fit_stage, *later,
                                                               own=own)
    if again is not None:
        prepared, described = again
    else:
        if not isinstance(source, (str, os.PathLike)):  # what only the reader takes has no use here
            read_options = {k: v for k, v in read_options.items()
                            if k not in prepare_options and k not in fit_options and v is not None}
        data, described = _as_data(source, read_options)
        compile_notice("closest")
        prepared = prepare(data, **prepare_options)
    key = (id(prepared), float(spacing), repr(sorted(fit_options.items())))
    if stages is not None and key in stages:
        fitted = stages[key][1]
        log.info("the outer surface at %g mm again (%s path, as built before)", spacing, prepared.path)
        return fitted, described, rest
    if prepared.path == "remesh":
        log.info("remeshing the surface (%s topology)", prepared.topology)
    else:
        log.info("fitting %d points (%s topology)", len(prepared.points), prepared.topology)
    stage = fit_stage(prepared, spacing, progress, **fit_options)
    done = getattr(progress, "done", None)
    if done:
        done()
    summary = fit_summary(stage)
    error = summary["fit_error"]
    log.info("%s (%s): RMS %.3f mm, max %.3f mm", error["name"], error["definition"], error["rms"], error["max"])
    fitted = Fit(stage, summary)
    if stages is not None:
        stages[key] = (prepared, fitted, described)  # the input kept with it, so that its id is not reused
    return fitted, described, rest


# ----------------------------------------------------------------------------- build

def build(source, thickness: float | None = None, layers=3, *, method: str = "geometric",
          spacing: float | None = None, allow_invalid: bool = False, layer_fractions=None, layer_names=None,
          progress=None, lumen=None, lumen_label=None, **options) -> Build:
    """Build the thick-walled hexahedral mesh of an organ, as ``thickwall build`` does.

    Parameters
    ----------
    source : str, Path, (n, 3) float array, meshio.Mesh, Cloud or TriangleSurface
    thickness : float or None
        Wall thickness ``d`` (mm); None with ``thickness_map=`` or a lumen.
    layers : int or LayerSpec
        Layers of hexahedra across the wall, or their fractions and names
        (:func:`thickwall.wall.layers.layer_spec`).
    method : {"mss", "geometric", "bspline", "normal"}
        Offset method.
    spacing : float, optional
        Edge length of the outer quads (mm). Not given: :data:`DEFAULT_SPACING`.
        A wall with a problem (:func:`wall_problems`), a cell under a scaled Jacobian of
        :data:`MIN_SCALED_JACOBIAN` or an outer surface farther from the input than
        :data:`REMESH_ERROR` is built again (a warning says why), the better kept:
        a wall on the B-spline path on the remesh path (a cloud on a surface reconstructed
        through it) unless ``path`` (``route``) was given; a geometric wall with the lumen
        gap kept open at two voxels; then a remeshed wall on quads half as wide unless
        ``spacing`` was given (:func:`thickwall.pipeline.acceptance.retried_wall`; report.json
        ``path``, ``method`` and ``spacing`` say what was tried); last, for a geometric wall
        that still misses, the mass-spring wall with the same retries. Only for ``method="mss"``
        and ``"geometric"``: the normal and B-spline offsets fold wherever the organ is
        sharper than the wall, on any surface.
    allow_invalid : bool
        Return a wall that has invalid cells or falls short of its target thickness
        instead of raising (its ``report["problems"]`` says what is wrong).
    lumen : str, Path, TriangleSurface or "inner", optional
        The wall's segmented inner side, in the coordinates of ``source`` (``scale`` applies
        to both): a surface file, a surface, or ``"inner"`` for the inner of two nested
        pieces of ``source`` (a body atlas's outer and lumen sides). The wall is built
        between the two and its thickness measured (no ``thickness`` then;
        ``min_thickness=`` where the lumen comes too close, default 0.5 mm).
    lumen_label : int or str, optional
        With a label volume, segmentation or TotalSegmentator folder: the lumen's label; the
        organ is the union of ``label`` and it.
    layer_fractions, layer_names : sequence (or comma-separated str), optional
        As ``--layer-fractions`` and ``--layer-names``: share of the local thickness and
        name per layer, outermost first (with a layer count).
    progress : callable(step, total, message), optional
    **options
        ``label``, ``largest``, ``topology``, ``path`` (``--path``; also taken as
        ``route``), ``gap``, ``options`` (MSSOptions), ``thickness_map`` (a path or a
        :class:`~thickwall.io.ThicknessMap`), ``fibre_angles`` (one per layer), ``order``,
        or any parameter of :func:`thickwall.io.read`, :func:`~thickwall.pipeline.prepare`,
        :func:`~thickwall.pipeline.fit_stage`, :func:`~thickwall.pipeline.build_wall`.

    Returns
    -------
    Build

    Raises
    ------
    InputError, GeometryError, FitError
        Bad input (the command line's exit code 2).
    InvalidWallError
        The wall is not valid or too thin, and ``allow_invalid`` is false (exit code 3).
    """
    options = _path_alias(options)
    source, options = _with_lumen(source, lumen, lumen_label, thickness, options)
    if thickness is not None:
        thickness = check_length(thickness, "thickness")
    if options.get("fibre_angles") is not None:  # a list, or comma-separated text as --fibre-angles takes
        options["fibre_angles"] = _listed(options["fibre_angles"], "fibre_angles", float) or None
    layers = layers_of(layers, layer_fractions, layer_names, options.get("fibre_angles"))
    thickness_map = options.get("thickness_map")
    if isinstance(thickness_map, (str, os.PathLike)):
        options["thickness_map"] = thickness_map = io.read_thickness_map(thickness_map)
    nominal = thickness if thickness_map is None or thickness is not None else float(thickness_map.thickness.max())
    if nominal is None and "lumen" in options:
        nominal = 1.0          # the wall's checks are made on its measured thickness (build_wall)
    if nominal is None:
        raise InputError("give a wall thickness or a thickness map")
    auto = spacing is None
    spacing = DEFAULT_SPACING if auto else spacing
    check_spacing(spacing)
    check_wall_options(nominal, layers.count, method, spacing)
    # The outer surfaces fitted or remeshed in this build, by input and spacing: the retries
    # below build other walls on the same surfaces (the same every time: both paths are
    # deterministic), and remeshing a real organ again takes 5-10 s.
    stages, remeshed = {}, {}
    built = []              # (summary, wall) of every wall built, in order: report.json "walls_built"

    def remesh(stage):
        # A B-spline stage's input made ready for the remesh path once per build (a cloud's
        # reconstruction takes 8 s or more, twice where it is trimmed at a cut); one that cannot
        # be made is not tried again by the retries either.
        if id(stage) not in remeshed:
            try:
                remeshed[id(stage)] = (stage, on_remesh_path(stage), None)
            except (GeometryError, FitError) as error:
                remeshed[id(stage)] = (stage, None, error)
        _, prepared, error = remeshed[id(stage)]
        if error is not None:
            raise error
        return prepared

    # Only the mass-spring and geometric walls are worth a retry: the normal and B-spline offsets
    # fold where the organ is sharper than the wall on any outer surface, remeshed or finer. The
    # path stays where the user chose it.
    retry = method in ("mss", "geometric")
    switch = options.get("route", "auto") == "auto" and retry
    early = None
    capped = None

    def caps_no_cut(stage):
        # A closed spline over a cloud's cut end is walled last, not first (below).
        why = cap_reason(stage.report) if stage.path == "bspline" else ""
        if why:
            raise _CapsCut(why)

    try:
        first = _fit_and_wall(source, thickness, layers, method, spacing, progress, options,
                              check=caps_no_cut if switch else None, stages=stages, built=built)
    except _CapsCut as cap:
        # The closed spline caps a cloud's cut end: a wall under the cap is walled where the organ
        # is not, and rank() puts it below any wall that caps nothing and has no problem, so the
        # remesh path (the reconstruction trimmed open where the points stop) comes first. In 21
        # held-out builds of cut clouds whose spline capped the cut (sets 5 and 11-14), the remesh
        # path's wall was kept every time (20 of the capped walls had invalid cells or were too
        # thin): the capped wall built first was time spent for nothing. It is built last, where
        # no other wall is valid and on target.
        fitted = next(reversed(stages.values()))
        described = fitted[2]
        capped = (fitted[0], described)         # the spline's input: its fit comes from the cache
        log.warning("the closed spline is %s; building the wall on the remesh path (a surface reconstructed "
                    "through the points, trimmed open where they stop)", cap)
        try:
            prepared = remesh(fitted[1].stage)
            first = _fit_and_wall(source, thickness, layers, method, spacing, progress, options,
                                  again=(prepared, described), stages=stages, built=built)
            early = {"used": "remesh", "switched_from": "bspline", "because": str(cap),
                     "surface": remesh_source(fitted[1].stage, prepared)}
        except (GeometryError, FitError) as error:
            log.warning("no wall on the remesh path (%s); building it on the closed spline", error)
            capped = None
            first = _fit_and_wall(source, thickness, layers, method, spacing, progress, options,
                                  again=(fitted[0], described), stages=stages, built=built)
    except FieldSizeError as error:
        # No wall at all on the B-spline surface: a closed spline squeezed flat over a cloud's
        # cut ends caps nearly every node, and its field's grid would be finer than any
        # budget. The remesh path, as where its wall misses (a wall the organ cannot hold, or
        # one too thin for any grid, is refused there again).
        fitted = next(reversed(stages.values()), None)
        if not (switch and fitted and fitted[1].stage.path == "bspline"):
            raise
        stage, described = fitted[1].stage, fitted[2]
        why = f"no wall ({error})"
        try:
            prepared = remesh(stage)
        except GeometryError:
            raise error from None
        log.warning("the B-spline surface takes no wall: %s; building it on the remesh path", error)
        try:
            first = _fit_and_wall(source, thickness, layers, method, spacing, progress, options,
                                  again=(prepared, described), stages=stages, built=built)
        except FieldSizeError as again:
            # Both surfaces squeezed flat (a reconstruction through the points of a collapsed
            # section can be too): say so for both, not only for the second.
            raise FieldSizeError(f"no wall on the B-spline surface ({error}) nor on the {remesh_source(stage, prepared)} "
                                 f"surface of the remesh path ({again}): the organ may be collapsed or its points "
                                 "too sparse where it is cut; give its surface instead") from None
        early = {"used": "remesh", "switched_from": "bspline", "because": why,
                 "surface": remesh_source(stage, prepared)}
    described = first[2]

    def attempt_with(wall_method, wall_options, check=None):
        """Builds the wall by ``wall_method`` with ``wall_options`` from a Prepared at a spacing."""
        def again(prepared, at):
            return _fit_and_wall(source, thickness, layers, wall_method, at, progress, wall_options,
                                 again=(prepared, described), check=check, stages=stages, built=built)
        return again

    attempt = attempt_with(method, options)

    def other_wall(wall_method, wall_options, what, check=None):
        """The wall again by ``wall_method`` with ``wall_options`` and the same retries, or None;
        ``check(stage)`` may refuse a stage before its wall is built (GeometryError)."""
        again = attempt_with(wall_method, wall_options, check)
        try:
            return better_wall(again(first[0].prepared, spacing), again, switch_path=switch, refine=auto,
                               remesh=remesh)
        except (GeometryError, FitError) as error:
            log.warning("no %s (%s)", what, error)
            return None

    # The retries, cheapest first (pipeline.acceptance.retried_wall): the other path; for a
    # geometric wall, the gap kept open at the same spacing; then finer quads.
    given = options.get("options")
    opened = None
    if method == "geometric" and "lumen" not in options and (given is None or isinstance(given, GeometricOptions)) \
            and not (given and given.open_voxels):
        # A slit narrower than two voxels of the field's grid (a collapsed section): the
        # geometric wall again, with the gap kept open at two voxels, if it is better.
        kept_open = replace(given or GeometricOptions(), open_voxels=2.0)

        def widens(stage):
            # Where the gap asked is two voxels of this spacing's grid already, the retry is the same wall.
            if options.get("thickness_map") is None:
                asked, h = gap_asked(stage.outer, nominal, options.get("gap"), kept_open)
                if kept_open.open_voxels * h <= asked:
                    raise GeometryError(f"the gap asked ({asked:.2g} mm) is already two voxels of the grid on "
                                        f"quads of {stage.spacing:g} mm: it would be the same wall")

        opened = attempt_with(method, {**options, "options": kept_open}, widens)
    best, tried = retried_wall(first, attempt, opened, switch_path=switch, refine=auto and retry, remesh=remesh)
    gap = tried.pop("gap")
    if gap and gap["kept"]:
        tried["method"] = {"used": method, "gap_kept_open": "two voxels", "because": gap["because"]}
    elif gap:
        tried["method"] = {"used": method, "tried": ["gap kept open at two voxels"]}
    else:
        tried["method"] = {"used": method}
    if early is not None:
        tried["path"] = early
    why = method_reason(best[1].report) if method == "geometric" and "lumen" not in options else ""
    if why:
        # Where the geometric wall still misses, the mass-spring wall with the same retries, if
        # it is better.
        log.warning("the geometric wall has %s; building the mass-spring (mss) wall instead", why)
        found = other_wall("mss", options, "mass-spring wall; the geometric wall is kept")
        if found and rank(found[0][0], found[0][1]) > rank(best[0], best[1]):
            best, tried = found[0], {**found[1], "method": {"used": "mss", "switched_from": method, "because": why}}
        elif found:
            log.warning("the mass-spring wall did no better; the geometric wall is kept")
            tried["method"] = {**tried["method"], "used": method,
                               "tried": tried["method"].get("tried", []) + ["mss"]}
    if capped is not None and wall_problems(best[1].report):
        # Last, where no wall on the remesh path is valid and on target: the wall under the cap by
        # the method asked (not its retries), kept if it ranks higher (fewer invalid cells, say).
        # Such a build is refused either way: the shared real rectum's cloud, built first on the
        # spline, kept its mass-spring wall there (202 inverted cells); now its remeshed one (205).
        log.warning("the wall on the remesh path has %s; building it on the closed spline over the cut as well",
                    "; ".join(wall_problems(best[1].report)))
        try:
            over = _fit_and_wall(source, thickness, layers, method, spacing, progress, options, again=capped,
                                 stages=stages, built=built)
        except (GeometryError, FitError) as error:
            log.warning("no wall on the closed spline (%s); the remeshed wall is kept", error)
        else:
            if rank(over[0], over[1]) > rank(best[0], best[1]):
                best = over
                tried = {**tried, "path": {"used": "bspline", "tried": ["remesh"]}, "method": {"used": method},
                         "spacing": {"mm": spacing}}
            else:
                log.warning("the wall on the closed spline did no better; the remeshed wall is kept")
    stage, wall, _, fitted = best
    used = {**tried["spacing"], "given": not auto}
    problems = wall_problems(wall.report)
    if problems and not allow_invalid:
        raise InvalidWallError(f"{'; '.join(problems)}; no wall written (allow_invalid / --allow-invalid "
                               "writes it anyway)")
    for problem in problems:
        log.warning("the wall has %s; kept anyway because of allow_invalid", problem)
    report = {"thickwall": __version__, "command": "build", "input": described, "units": "mm",
              "fit": fitted.report, "wall": wall.report, "thickness": wall.report["thickness"],
              "thickness_vs_target": wall.report["thickness_vs_target"], "valid": not problems,
              "problems": problems, "spacing": used, "path": tried["path"],
              "method": tried["method"], "walls_built": [{**summary, "kept": other is wall} for summary, other in built]}
    return Build(fitted, wall, report)


def _with_lumen(source, lumen, lumen_label, thickness, options: dict):
    """``source`` and ``options`` with the lumen resolved into ``options["lumen"]`` (a TriangleSurface).

    ``lumen_label``: the organ (the union of ``label`` and the lumen label) and the lumen
    from one label volume; ``lumen="inner"``: the two nested pieces of ``source``; a path:
    the lumen's own file, read with ``source``'s ``scale``.
    """
    if lumen is None and lumen_label is None:
        return source, options
    if thickness is not None or options.get("thickness_map") is not None:
        raise InputError("a wall between an organ and its segmented lumen takes its thickness from the two: "
                         "give no wall thickness (-t) or thickness map with a lumen")
    if lumen is not None and lumen_label is not None:
        raise InputError("give the lumen as a file or 'inner' (--lumen), or as a label (--lumen-label), not both")
    options = dict(options)
    read = {k: options.pop(k) for k in ("label", "largest", "scale") if k in options}
    if not isinstance(source, (str, os.PathLike)) and (lumen_label is not None or lumen == "inner"):
        raise InputError("--lumen inner and --lumen-label read the lumen from the input file: give a path")
    if lumen_label is not None:
        organ, lumen_surface = io.label_and_lumen(Path(source), read.pop("label", None), lumen_label, **read)
        options["lumen"] = lumen_surface
        return organ, options
    if isinstance(lumen, str) and lumen.strip().lower() == "inner":
        surface = io.read(Path(source), **{k: v for k, v in read.items() if k != "largest"})
        if not isinstance(surface, TriangleSurface):
            raise InputError("--lumen inner takes the inner of two nested surfaces of the input file; "
                             f"{source} holds points, not a surface")
        organ, lumen_surface = io.split_nested(surface)
        options["lumen"] = lumen_surface
        return organ, options
    if isinstance(lumen, (str, os.PathLike)):
        lumen_surface = io.read(Path(lumen), **({"scale": read["scale"]} if "scale" in read else {}))
    else:
        lumen_surface = lumen
    if not isinstance(lumen_surface, TriangleSurface):
        raise InputError(f"the lumen must be a triangle surface (a surface file, or 'inner'), got "
                         f"{type(lumen_surface).__name__}")
    options["lumen"] = io.orient_outward(TriangleSurface(lumen_surface.points, lumen_surface.triangles), "the lumen")
    options.update(read)
    return source, options


class _CapsCut(GeometryError):
    """The closed spline fitted to a cloud caps its cut end (:func:`build` walls it last); never raised out of it."""


def _fit_and_wall(source, thickness, layers, method, spacing, progress, options, again=None, check=None,
                  stages=None, built=None):
    """The fit and the wall at one spacing: (FitStage, Wall, input description, Fit); ``again``, ``stages`` as
    :func:`_fit`'s; ``check(stage)``, if given, may refuse the fitted stage (GeometryError) before the wall
    is built; ``built``, a list, gets ``(summary, wall)`` of the wall (:func:`_wall_summary`)."""
    fitted, described, (wall_options,) = _fit(source, spacing, progress, dict(options), (build_wall,), again,
                                              own=_own_keywords(build), stages=stages)
    if check is not None:
        check(fitted.stage)
    log.info("offsetting by %s: %s, %d layers", method, _thickness_words(thickness, options.get("thickness_map")),
             layers.count)
    if method == "mss":
        compile_notice()
    elif method == "geometric":
        compile_notice("closest")
    start = time.perf_counter()
    wall = build_wall(fitted.stage, thickness, layers, method, progress=progress, **wall_options)
    if built is not None:
        built.append((_wall_summary(fitted.stage, wall, method, wall_options, time.perf_counter() - start), wall))
    done = getattr(progress, "done", None)
    if done:
        done()
    return fitted.stage, wall, described, fitted


def _wall_summary(stage: FitStage, wall, method: str, wall_options: dict, seconds: float) -> dict:
    """One wall a build made, as report.json ``walls_built`` lists it."""
    summary = {"method": method, "path": stage.path, "spacing_mm": stage.spacing}
    voxels = getattr(wall_options.get("options"), "open_voxels", None)
    if voxels:
        summary["gap_kept_open_voxels"] = voxels
    summary.update({"cells": int(len(wall.mesh.hexahedra)),
                    "min_scaled_jacobian": wall.report["scaled_jacobian"]["min"],
                    "share_within_10pct_of_target": wall.report["thickness_vs_target"]["share_within_10pct"],
                    "problems": wall_problems(wall.report), "seconds": round(seconds, 2)})
    return summary


def _thickness_words(thickness, thickness_map) -> str:
    """The thickness asked for, as the log says it: ``d = 3 mm``, or the map's range."""
    if thickness is not None:
        return f"d = {thickness:g} mm"
    if thickness_map is None:
        return "thickness measured between the outer surface and the segmented lumen"
    values = thickness_map.thickness
    where = f" {thickness_map.source}" if getattr(thickness_map, "source", None) else ""
    return f"thickness from the map{where} ({float(values.min()):.3g}–{float(values.max()):.3g} mm)"


def compile_notice(kernel: str = "mss") -> None:
    """Say, before it happens, that numba compiles a family of kernels ("mss": the mass-spring
    offset's, "closest": the closest-point search's): when its main kernel's cache index
    (numba's own path for it, ``NUMBA_CACHE_DIR`` included) is not on disk yet."""
    if kernel == "mss":
        from .wall.offset.kernels import mss_steps as main
        what = "the mass-spring kernels once, about 40 s"
    else:
        from .mesh.kernels import bvh_closest as main
        what = "the closest-point kernels once, about 10 s"
    cache = getattr(main, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    if index and not os.path.exists(index):
        log.info("compiling %s (numba caches it for the next runs)", what)


def write_html(directory, stage: FitStage, walls: dict, chosen: str, tables: dict, problems=(),
               title: str | None = None, plotly_js: str | None = None) -> Path:
    """report.html of wall ``walls[chosen]`` (the others compared in its thickness plots); a wall on a
    thickness map is measured against each node's own target, as in its report.json."""
    from .report import write_report
    wall = walls[chosen]
    mapped = wall.report.get("thickness_map")
    target = wall.node_thickness if mapped is not None else None
    thickness = f"d = {wall.thickness:g} mm" if target is None else \
        f"thickness map {float(target.min()):.3g}–{float(target.max()):.3g} mm"
    if wall.report.get("lumen"):
        thickness = (f"to the segmented lumen, measured thickness {float(wall.node_thickness.min()):.3g}–"
                     f"{float(wall.node_thickness.max()):.3g} mm")
    title = title or f"thickwall: {chosen} wall, {thickness}, {wall.mesh.n_layers} layers"
    return write_report(directory, outer=stage.outer, fit_error=fit_error_at_nodes(stage), inner=wall.inner,
                        thickness=wall.measured_thickness, nominal=wall.thickness, wall=wall.mesh,
                        scaled_jacobian=wall.mesh.cell_data["scaled_jacobian"],
                        methods={m: w.measured_thickness for m, w in walls.items()}, tables=tables, title=title,
                        problems=list(problems), fit_summary=fit_summary(stage)["fit_error"], target=target,
                        target_source=(mapped or {}).get("source"), plotly_js=plotly_js,
                        measured=wall.report.get("measured_thickness"))
