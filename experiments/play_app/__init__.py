"""Humans in the loop: a local web page to play the setter or the solver of the Playhouse.

Modules (one job each):
  textio     typed text -> contract token ids, with a notice when it was cut or had unknown words
  controls   the browser's key/mouse state -> one contract action
  grounding  a human setter's sentence -> (prompt, args, answer) for the scripted expert
  backend    env + solver (expert, agent checkpoint, or a human), jitted and compiled once
  recorder   sessions on disk: RLDS/TFDS episodes, judgements, Wilson summaries
  session    one live game: the 15 Hz loop body, roles, conversation, interactions
  viewer     the third-person view in a low-priority child process (and the JPEG encoder)
  server     the aiohttp app (page, websocket, real-time game clock, summary)
  access     who may use it: the token printed at start, the page's own origin
  messages   what a client may send, type-checked before it reaches the session
Entry point: `python -m experiments.play --help`.
"""
