"""Train / val splits by geography: leakage of a split pair, geographically disjoint pairs, split files.

docs/splits.md: :mod:`sdprep.splits.leakage` measures how many val keyframes lie within a few metres
of a train keyframe and builds a pair with none within ``min_distance_m``;
:mod:`sdprep.datasets.split_files` writes and reads the split file (schema ``split.schema.json``) that
``sdprep rasterize --split-file`` takes, and reads the published geographical splits of Lilja et al.
"""
