"""The paper's controller on the runtime API: worker and guide scripts, shapes, missions.

Scripts: ``agents.worker:Worker`` and ``agents.guide:Guide``. Missions: ``agents.missions``.
Swarm ids used by the scripts (runtime swarms are plain ints):
"""
WORKERS = 1  # swarm every worker joins
GUIDES = 2   # swarm every guide joins; workers tell guides from workers by it
