"""The fcm-people client: the wire format (:mod:`client.wire`), capture and senders.

Import the submodule you need (``from client.wire import encode_frame``); this package imports
nothing itself so that a robot pulls in only what it uses.
"""
