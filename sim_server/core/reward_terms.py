"""Names of the reward terms, in the column order of ``StepResult.terms`` and of the wire's outcome.

What each term rewards: docs/model.md#11-reward.
"""

REWARD_TERMS = ("energy", "hazard", "vertiport", "population", "step", "action")
