"""Queued websocket writes that Panel (1.9.4, ``panel.io.document``) can leave unsent.

When a session's changes meet a write to its websocket still in flight, Panel queues them as
messages (``_WRITE_MSGS``), marks the session's writes blocked (``_WRITE_BLOCK``) and starts a task
(``_dispatch_msgs``) that sends the queue. A task that has sent its messages clears the block
when its writes complete, also when a newer message was queued while it waited; if that message's
own task runs after this, it finds the block clear and returns without sending it. The message waits
for the session's next write, which may never come: the browser never sees the result of the run
it asked for (about one ω₁ change in 200-500 in benchmarks/load_test.py; tests/test_panel_writes.py
replays the interleaving).

``install()`` makes every such task end by checking the queue: messages left with no block set
are sent by a new task, as a message queued a moment later would be.
"""

from __future__ import annotations

import functools

import panel.io.document as panel_document


def install() -> None:
    """Wrap Panel's queue-sending task (once per process; the module-level name is the one its
    callers look up, including the task's own re-scheduling)."""
    original = panel_document._dispatch_msgs
    if getattr(original, "wispsim_checks_queue", False):
        return

    @functools.wraps(original)
    async def dispatch_msgs(doc):
        await original(doc)
        if doc not in panel_document._WRITE_BLOCK and panel_document._WRITE_MSGS.get(doc):
            panel_document._WRITE_BLOCK[doc] = True
            panel_document._dispatch_write_task(doc, dispatch_msgs, doc)

    dispatch_msgs.wispsim_checks_queue = True
    panel_document._dispatch_msgs = dispatch_msgs
