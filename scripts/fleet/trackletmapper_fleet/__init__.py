"""TrackletMapper's fleet driver: the pipeline over many recordings on a Ray cluster.

The driver reads a manifest (:mod:`.manifest`), turns it into a graph of tasks, each one
``trackletmapper`` command (:mod:`.graph`), and runs the graph as Ray tasks
(:mod:`.runner`), which write the same files the commands write when run by hand. Maps
are reduced from per-run shards by a tree of merges whose shape is fixed by the manifest,
and the merges are associative, so the result does not depend on the number of nodes or
the order in which tasks finish. Every task's completion is a marker keyed by its inputs:
a rerun skips what is done. :mod:`.report` writes the job report.
"""
