"""The pool of compiled states: what it tells of the automata it holds."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from marbctl.engine.compile import Pool
from marbctl.model import Automaton
from marbctl.model.wire import encode
from tests.model.strategies import automata, few_examples


@few_examples
@given(st.lists(automata(max_states=6), min_size=1, max_size=4))
def test_the_engines_pool_counts_the_same_size(genomes: list[Automaton]) -> None:
    pool = Pool()
    for a in genomes:
        pool.automaton(a)
    for a in genomes:
        fresh = Automaton(a.states, a.initial)  # no size kept on it yet
        assert pool.wire_size(fresh) == len(encode(a))
