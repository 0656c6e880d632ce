"""Exports for other projects' loaders: MapTRv2's info files with the aligned SD prior (docs/maptrv2.md).

- :mod:`sdprep.export.maptrv2`: ``export_maptrv2`` (``sdprep export maptrv2``), ``read_infos``;
- :mod:`sdprep.export.safe_pickle`: the numpy-1-portable writer and the unpickler that loads only
  numpy arrays and plain values;
- :mod:`sdprep.export.sd_prior`: ``sd_map`` as a model takes it (fixed-count polylines with a one-hot
  class, a BEV raster on MapTR's grid), no mmcv;
- :mod:`sdprep.export.figures`: the per-sample check figures.

Nothing is imported here, so that ``import sdprep.export.safe_pickle`` stays light.
"""
