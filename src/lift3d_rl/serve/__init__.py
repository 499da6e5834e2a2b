"""Serve a trained policy to a robot process: ``python -m lift3d_rl.serve <run dir>``.

The server (:mod:`lift3d_rl.serve.server`) loads the run with
:func:`lift3d_rl.deploy.load_policy` and answers websocket requests: msgpack maps with
numpy arrays packed as openpi's ``msgpack_numpy`` packs them. Two conventions share the
port: ours (maps with a ``"type"``: ``act``, ``reset``, ``health``, ``metadata``), spoken
by :class:`lift3d_rl.serve.client.PolicyClient`, and openpi's (a bare observation map in,
a bare map with ``actions`` out), spoken by ``openpi_client.WebsocketClientPolicy``
unchanged. The client (:mod:`lift3d_rl.serve.client`) needs only numpy, msgpack and
websockets. Nothing is imported here, so ``import lift3d_rl.serve.client`` stays light.
"""
