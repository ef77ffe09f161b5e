"""The acquisition contract: what an acquisition is and what each of its backdrops shows.

Numpy, zarr and JSON only (no renderer): the ground floor that the simulator (``envmatte.simulate``, a
scene's light transport traced by Mitsuba), the capture loop (``envmatte.capture``, a monitor and a
camera) and the extraction (``envmatte.extract``) all stand on, and the only thing they share.

- :mod:`.store`: the acquisition on disk (frames, reference frames, manifest, ground truth; zarr);
  :mod:`.manifest` its validation, :mod:`.storage` its tiled arrays, :mod:`.preview` its picture;
- :mod:`.plan`: frame entries and plans (which backdrops, in which order), :mod:`.backdrops` the pattern
  images of Eq. (2) and the baselines', :mod:`.phases` the phase settings of Section 4.1, :mod:`.seeds`
  their random streams;
- :mod:`.devices`: display and camera transfer functions and noise; :mod:`.compose`: a frame from a
  transport, ``C = F + T B`` (Eq. (1)).
"""

from .store import Acquisition, open_acquisition, write_acquisition

__all__ = ["Acquisition", "open_acquisition", "write_acquisition"]
