"""Collision detection for deformed hybrid bodies (paper 3.4.2, DESIGN.md section 7).

aabb: AABB hierarchy over render triangles, topology built once on the rest shape, refit from the
deformed positions each step; ground: infinite planes; narrow: object-object vertex/triangle
closest points with the normal from the overlap; cluster: one contact per cluster of nearby points;
detect: the stage that runs them for a whole scene state and returns a :class:`Contacts` set.
"""
from .aabb import AABBTree, build_tree, face_boxes, query_pairs, refit, refit_stack
from .contacts import Contacts

__all__ = ["AABBTree", "build_tree", "refit", "refit_stack", "face_boxes", "query_pairs", "Contacts"]
