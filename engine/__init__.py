"""sketchanim engine: strokes -> dynamic lines of action -> matched skeleton -> clip.

Pure numpy/scipy. The engine never opens a file and never imports a format library or click.

Glossary (used in every module)
-------------------------------
Units         metres, seconds, radians inside the engine; degrees only at the file/CLI edge.
Axes          +Y up, right-handed; a character faces +Z as glTF recommends.
Quaternions   ``(..., 4)`` arrays in scipy's scalar-last ``(x, y, z, w)`` order.
Matrices      ``(..., 3, 3)`` rotations act on column vectors: ``world = R @ local``.
Canvas        pixels, origin top-left, +x right, +y down (SVG convention).

Letters for array axes
    T   frames (output samples in time)
    J   joints of a skeleton, parents before children
    N   samples of a stroke as recorded
    S   samples along a line of action (the line parameter ``s`` in [0, 1])
    M   key lines of one body line

Section and equation numbers (§5.4.1, eq 5.10) refer to the thesis in
``shared/reference/000_7e2e79064ee1aa5c.txt``.
"""
