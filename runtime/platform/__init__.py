"""The process platform: what runs robot VMs as processes and connects them to the world.

The lockstep wire codec (``wire``), every key expression (``keys``), the zenoh session
(``transport``, the one module of runtime/ that imports zenoh), the robot host process (``host``, with its
zenoh-free core ``hostcore``), the real-time period clock (``rtclock``), signal handling for
processes whose main thread blocks in a channel (``signals``) and garbage collection between
steps (``idlegc``), and whatever else serves robots as processes rather than scripts. Behaviour
scripts never import this package; the script API and the VM in ``runtime`` do not either
(``tests/test_imports.py`` checks both).
"""
