"""Onboard algorithms that ship with IMFlySim: a formation follower and a pursuit (docs/swarm.md).

Name them in a scenario as ``imflysim.swarm.examples.formation_follower:FormationFollower``
and ``imflysim.swarm.examples.pursuit:Pursuit``; they are also templates for your own.
"""
