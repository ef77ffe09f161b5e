"""envmatte: environment matting by compressive sensing (Qian, Gong & Yang, ICCV 2015), simulated and scored.

One installed package, one arrow per subpackage (``docs/methods.md``)::

    envmatte.acquisition  the contract: what an acquisition is, what its backdrops show (numpy only)
    envmatte.simulate     scene -> light transport -> acquisition (Mitsuba)
    envmatte.capture      monitor + camera -> acquisition
    envmatte.extract      acquisition -> environment matte
    envmatte.evaluate     matte -> metrics -> sweeps and reports
    envmatte.scenes       built-in scene files (data)

simulate, capture and extract stand on the contract alone and know nothing of each other.

The roof itself holds only what every arrow shares, :mod:`envmatte.errors`
and :mod:`envmatte.registry` (they import nothing of the project), and the
command line :mod:`envmatte.cli`, which imports them all. Importing this
module loads nothing else, so the subpackages can import the shared modules
without a cycle.
"""

__version__ = "0.1.0"
