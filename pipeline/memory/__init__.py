"""LagMemo language memory: instance features, two-level codebook, 2D-3D association, query.

Public API:

* :func:`pipeline.memory.build.build_memory` / :func:`~pipeline.memory.build.write_memory`
  (the ``memory`` stage), inputs from :func:`pipeline.memory.data.load_inputs`;
* :class:`pipeline.memory.query.MemoryIndex` — ``MemoryIndex.from_artifact(art).query(emb, top_k=5)``
  -> ``(xyz [k, 3] float32 world, scores [k] float32)`` for either quantizer;
* building blocks: :func:`~pipeline.memory.kmeans.kmeans`, :mod:`~pipeline.memory.features`
  (losses), :mod:`~pipeline.memory.codebook`, :mod:`~pipeline.memory.association`,
  :mod:`~pipeline.memory.autoencoder`, :class:`~pipeline.memory.render.WeightCache`.

See ``docs/memory.md``.
"""
