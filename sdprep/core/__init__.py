"""The shared domain types, below every stage: samples, map layers, road surfaces, store array names.

Every stage imports these; they import nothing of the stages (docs/index.md draws the floors):
:mod:`sdprep.core.samples` (what a store holds per sample), :mod:`sdprep.core.layers` (a channel's
geometry with its STRtree), :mod:`sdprep.core.surface` (the HD road surface),
:mod:`sdprep.core.arrays` (the names of a store's arrays), :mod:`sdprep.core.memory` (freed heap
back to the OS between phases). The records that pass between stages are
:mod:`sdprep.records`, on the same floor.
"""
