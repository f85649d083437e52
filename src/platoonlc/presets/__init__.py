"""Shipped configurations (``--preset NAME``), as TOML over the base configuration of
:mod:`platoonlc.config` (the ``per-step`` preset): ``default`` (the car a vehicle engineer
would accept: comfort limits, RSS rows, emergency braking, a tyre-model plant), ``paper``
(the paper's parameters, every addition that can be dropped dropped) and ``realistic`` (the
printed rate bounds of a comfortable car, with a horizon long enough for lane changes at
congested speeds). ``platoonlc config --preset NAME`` prints the effective configuration."""
