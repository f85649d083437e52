"""Shipped configurations (``--preset NAME``), as TOML over the defaults of
:mod:`platoonlc.config`: ``paper`` (the paper's parameters, every addition that can be
dropped dropped) and ``realistic`` (the printed rate bounds of a comfortable car, with a
horizon long enough for lane changes at congested speeds). ``platoonlc config --preset NAME``
prints the effective configuration."""
