"""The organs of one segmentation walled together, never entering each other (``thickwall scene``).

A stage package over the single-organ pipeline: :mod:`.separate` moves the organs' outer
surfaces ``gap`` apart (and out of the obstacles) by a rule on their distances,
:mod:`.build` walls each organ with :func:`thickwall.api.build` and measures the walls
against each other (gaps, nodes inside another organ, contact pairs and their areas), and
:mod:`.export` writes the scene's own files beside each organ's.

The scene's solver files with its contact pairs are :func:`thickwall.export.abaqus.write_scene_inp`
and :func:`thickwall.export.febio.write_scene_feb`, its Gmsh mesh
:func:`thickwall.export.gmsh.write_scene_msh`, its report
:func:`thickwall.report.scene.write_scene_report`. An organ of several pieces is walled piece by
piece (:func:`~thickwall.scene.build.organ_pieces`), each its own member of the scene, in its own
folder (:func:`~thickwall.scene.build.wall_folders`).
"""

from .build import CONTACT_MARGIN, DEFAULT_GAP, Scene, build_scene, measure_walls, parse_organs, wall_folders
from .separate import separate_surfaces, surface_gap

__all__ = ["Scene", "build_scene", "measure_walls", "parse_organs", "separate_surfaces", "surface_gap",
           "wall_folders", "DEFAULT_GAP", "CONTACT_MARGIN"]
