"""The C layer of the fast backend's native QP path (``ocp_qp.c``); built by
``python -m platoonlc.planning.native build`` (``make`` runs it), see
:mod:`platoonlc.planning.hpipm`."""
