"""Names of the reward terms, in the column order of ``StepResult.terms`` and of the wire's outcome.

What each term rewards: docs/model.md#11-reward. The names are wire vocabulary, declared in
:mod:`protocol.vocabulary`; this module keeps them importable beside the core.
"""

from protocol.vocabulary import REWARD_TERMS

__all__ = ["REWARD_TERMS"]
