"""Tasks: the controllers assembled for one task each, one folder per task.

``tasks.bongo``: the bongo-board cascade (controller ``rhc``, thesis §6.2-6.3).
``tasks.seesaw``: the seesaw scenarios' settings of the Policy Mixing controller
(controller ``mixing``, thesis §6.1).  A task folder may import every layer below
``tasks`` (policies, cascade, models, ...), never ``sim``, ``experiments``, ``reports``
or ``cli``.
"""
