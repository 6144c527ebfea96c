"""``lola campaign``: seeded scenes from a documented distribution, run in lockstep in parallel
(or one at a time in the realtime process group).

``scenes`` draws a scene from its seed, ``scene_file`` writes it as a scenario file, ``plant``
checks which simulated plants this tree can run, ``classify`` puts a finished run into one
outcome class, ``run`` runs scenes in a pool of worker processes or in the realtime group,
``progress`` shows the one-line progress, ``summary`` builds the ``lola.campaign/1`` JSON and its
text, ``plots`` its figures, ``compare`` matches two campaigns' outcomes scene by scene and
``cmd`` is the command line. The distribution, the classes and the schema: docs/campaign.md.
"""

#: the scene kinds (``scenes``); here so that the command line's help needs no heavy import
KINDS = ("static", "late", "turning", "moving")
