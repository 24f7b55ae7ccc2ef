"""The safe guidance (docs/safety.md): the layer after the multiplexer and what feeds it.

- :mod:`.geometry` -- relative motion of a pair and the freshness of a report (one owner);
- :mod:`.barrier` -- the barrier filter; :mod:`.qp2` -- its quadratic program;
- :mod:`.sense` -- encounters, advisories and the rules of the air; :mod:`.encounter` -- the
  encounter Dec-POMDP as the agent flies it;
- :mod:`.reconfig` -- planned reconfigurations; :mod:`.tracking` -- the look-ahead law.
"""
