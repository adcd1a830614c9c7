"""Corpora: the on-disk format and its validator (`format`), the procedural demo corpus
(`demo`), and importers (`ballroom`, `ballroom_skeleton`; `bvh_import` for a BVH take,
its music and labels, behind `l2d corpus bvh`).
"""
