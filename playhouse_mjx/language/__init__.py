"""Language games: tokenizer, scripted setter, judge and the game state machine.

Public names: `PROMPTS`, `INSTRUCTIONS`, `QUESTIONS`, `RELATIONS`, `ANSWERS`, `answer_words`,
`answer_id`, `answer_tokens(game, key)`, `clarify_tokens(category, key)`, `empty_game`, `init_game`, `step_game`, `JUDGE_VERSION`,
`encode`, `decode`. See prompts.py for the meaning of `Game.args` per prompt.
"""
from playhouse_mjx.language.prompts import (ANSWERS, INSTRUCTIONS, PROMPTS, QUESTIONS, RELATIONS,
                                            VARIANT_NAMES, answer_id, answer_kind, answer_words)
from playhouse_mjx.language.tokenizer import decode, encode
from playhouse_mjx.language.answers import answer_tokens, answer_tokens_for, clarify_tokens
from playhouse_mjx.language.judge import JUDGE_VERSION
from playhouse_mjx.language.game import empty_game, init_game, step_game

__all__ = [
    'ANSWERS', 'INSTRUCTIONS', 'PROMPTS', 'QUESTIONS', 'RELATIONS', 'VARIANT_NAMES', 'answer_id',
    'answer_kind', 'answer_words', 'decode', 'encode', 'answer_tokens', 'answer_tokens_for',
    'clarify_tokens', 'JUDGE_VERSION', 'empty_game', 'init_game', 'step_game'
]
