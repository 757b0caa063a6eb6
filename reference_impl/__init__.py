"""The reference pipeline: one module per stage of the course's standard graphics pipeline.

``transform`` → ``clip`` (culling and clipping) → ``raster`` (rasterization and attribute
interpolation) → ``shade`` (fragment shading) → ``visibility`` (depth, stencil, blending) →
``color`` (encoding and colour spaces). :func:`render` in :mod:`.pipeline` runs them in order.
"""
