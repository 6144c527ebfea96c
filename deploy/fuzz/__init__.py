"""Structure-aware fuzzing of every decoder of outside input (``lola fuzz``; docs/reliability.md).

Every process decodes what arrives on zenoh from any peer, and the launcher reads scenario files
typed by people: a decoder must return a valid value or raise its module's own error type with a
reason, as any other exception would end the callback or process that got it.

- ``examples``: the valid inputs the mutations start from;
- ``mutate``: the generators of bad input, and ``Target``, which draws a channel's inputs;
- ``toml_text``: values as TOML text (the scenario channel's encoding);
- ``oracles``: what counts as wrongly accepted, checked apart from the validators;
- ``targets``: one target per decoder (``CHANNELS``);
- ``run``: the run of one channel, its counts, and the command line.
"""
