"""The actuator bus between the controller and the simhost (``docs/channels.md``, "The actuator
bus"): one module per concept, imported directly.

- ``layout``: the blocks' fields, the header, offsets and layout hash; mode and status words;
- ``seqlock``: the sequence-locked block and the memory fences it needs;
- ``wakeup``: the FIFOs that wake the peer after a publication;
- ``sides``: the simhost's and the controller's ends (and what both transports' ends share);
- ``segment``: the shared-memory segment (``ShmBus``): run ids, creation, attachment, clean-up;
- ``errors``: the bus's exceptions;
- ``zenoh_transport``: the same two ends over zenoh, for a simulator on another host.
"""
