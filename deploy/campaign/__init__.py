"""``lola campaign``: seeded scenes from a documented distribution, run in lockstep in parallel.

``scenes`` draws a scene from its seed, ``scene_file`` writes it as a scenario file, ``plant``
checks which simulated plants this tree can run, ``classify`` puts a finished run into one
outcome class, ``run`` runs scenes in a pool of worker processes, ``progress`` shows the one-line
progress, ``summary`` builds the ``lola.campaign/1`` JSON and its text, ``plots`` its figures and
``cmd`` is the command line. The distribution, the classes and the schema: docs/campaign.md.
"""

#: the scene kinds (``scenes``); here so that the command line's help needs no heavy import
KINDS = ("static", "late", "turning", "moving")
