"""Serve a trained policy to a robot process: ``python -m lift3d_rl.serve <run dir>``.

The server (:mod:`lift3d_rl.serve.server`) loads the run with
:func:`lift3d_rl.deploy.load_policy` and answers websocket requests (msgpack with numpy
payloads); the client (:mod:`lift3d_rl.serve.client`) needs only numpy, msgpack and
websockets. Nothing is imported here, so ``import lift3d_rl.serve.client`` stays light.
"""
