"""Deep RL for contingency management: the shared attention encoder, SACD-A, D2MAV-A, training.

The agents: docs/agents.md#sacd-a-and-d2mav-a; their training: docs/training.md.

Everything here imports torch; nothing outside ``agent_client.drl`` (and the lazily loaded DRL agent
kinds) does, so the simulator, the heuristic agent and ``aamcm sim`` run without it.
"""
