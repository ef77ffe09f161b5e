"""Real captures: a monitor and a camera -> an acquisition.

The other way to the acquisition arrow besides the simulator. :mod:`.slides`
writes every backdrop a method needs as image files for a real monitor (with
a capture manifest and a full-screen slideshow page); :mod:`.photos` reads the
photographs or the video of them back, linearises them (:mod:`.response`),
checks count and order against the manifest (:mod:`.order`) and writes an
acquisition that every extraction method reads like a simulated one.
"""
