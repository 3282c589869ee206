"""Corrections to Panel 1.9.4 and Bokeh 3.9.2 (the versions in requirements.lock) for a server many
sessions share.

* A model's serialization reads only the properties it sends. Bokeh's
  ``HasProps.query_properties_with_values`` without defaults worked out the (themed) default of
  every property of the model first and dropped it after (its own TODO says so): the browser's
  pull of a page took 86 ms of CPU, now 15 ms, for the same message (tested), and every part of
  a page sent after the pull is cheaper the same way. A required property left unset is no longer
  an error at serialization, only where Bokeh validates the document.

* Bokeh's error diagnostics are off: with them, every property callback a model gets checked its
  signature with ``inspect.signature``, and Panel gives each widget's model about seven, all its
  own and the same each time: 5-10 % of the server's CPU time to build a session (the median of
  six session builds, 630-685 ms with them, 600-630 ms without). An undefined attribute's error
  still names it; only the close-match suggestions go.

* A session counts as connected from the moment its browser pulls the document. Panel drops the
  model changes made under ``hold`` while a session is not yet connected, since the document "is
  serialized in full once the session connects" (panel.io.document), but it marks the session
  connected only when the browser reports the document rendered (Bokeh's DocumentReady, up to
  seconds after the pull). A change in between, such as a part of the page built in its own turn of
  the event loop (main.py) or the first update of a run, never reached that browser: cards missing
  from the sidebar, and bokeh.client sessions of benchmarks/load_test.py failing on patches that
  name models they never received. From the pull on, every change goes out as a patch after the
  pulled document, which already holds the changes made before it.
* A property change works out the component's design (its stylesheets) only when the change is to
  its stylesheets, the one case that uses it. Panel did it for every change, resolving the theme's
  two CSS file names on disk each time: 10-13 % of the server's time in the load test
  (benchmarks/load_test.py, sampled with py-spy).
* An absolute file name held by a ``param.Filename`` is resolved on disk once: an HTML pane's
  update still works out its design, and there the theme's CSS names took 90 % of the time.
* A session's queued websocket messages are all sent. When a change meets a write still in
  flight, Panel queues it (``_WRITE_MSGS``), blocks the session's writes (``_WRITE_BLOCK``) and
  starts a task (``_dispatch_msgs``) that sends the queue. A task clears the block when its writes
  complete, also when a newer message was queued while it waited; if that message's own task runs
  after this, it finds the block clear and returns without sending it. The message waited for the
  session's next write, which may never come: the summary of the run a user asked for never
  arrived (about one ω₁ change in 200-500 in benchmarks/load_test.py; tests/test_panel_patches.py
  replays the interleaving). Each such task now ends by sending, from a new task, what is left
  queued with no block set.
"""

from __future__ import annotations

import functools
import os

import panel.io.document as panel_document

from bokeh.core.has_props import HasProps
from bokeh.core.property.descriptors import UnsetValueError
from bokeh.core.property.singletons import Undefined
from bokeh.core.property.wrappers import PropertyValueContainer
from bokeh.server.session import ServerSession, _needs_document_lock
from bokeh.settings import settings
from panel.io.state import state
from panel.reactive import Reactive
from param.parameters import Filename


def _serialize_only_what_is_sent():
    def query_properties_with_values(self, query, *, include_defaults=True, include_undefined=False):
        keys = self.properties(_with_props=True)
        themed_keys: set[str] = set()
        if include_defaults:
            selected = set(keys)
        else:
            selected = set(self._property_values) | set(self._unstable_default_values)
            themed_keys = set(self.themed_values() or ())
            selected |= themed_keys
        result = {}
        for key in keys:
            if key not in selected:  # Bokeh's version reads the value first
                continue
            descriptor = self.lookup(key)
            if not query(descriptor):
                continue
            try:
                value = descriptor.get_value(self)
            except UnsetValueError:
                if not include_undefined:
                    raise
                value = Undefined
            else:
                if (not include_defaults and key not in themed_keys and isinstance(value, PropertyValueContainer)
                        and key in self._unstable_default_values):
                    continue
            result[key] = value
        return result

    query_properties_with_values.bokeh_original = HasProps.query_properties_with_values
    HasProps.query_properties_with_values = query_properties_with_values


def _connect_at_pull():
    pull = ServerSession._handle_pull.__wrapped__  # the method inside Bokeh's document-lock wrapper

    def handle_pull(self, message, connection):
        state._connected[self.document] = True
        return pull(self, message, connection)

    ServerSession._handle_pull = _needs_document_lock(handle_pull)


def _design_only_for_stylesheets():
    update_properties = Reactive._update_properties

    def _update_properties(self, *events, doc):
        if any(e.name == "stylesheets" for e in events):
            return update_properties(self, *events, doc=doc)
        return self._process_param_change({e.name: e.new for e in events})

    Reactive._update_properties = _update_properties


def _absolute_file_names_resolved_once():
    resolve = Filename._resolve
    resolved: dict = {}

    def _resolve(self, path):
        if not os.path.isabs(path):
            return resolve(self, path)
        if path not in resolved:
            resolved[path] = resolve(self, path)
        return resolved[path]

    Filename._resolve = _resolve


def _queued_writes_always_sent():
    """Wrap Panel's queue-sending task; the module-level name is the one its callers look up,
    including the task's own re-scheduling."""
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


settings.perform_error_diagnostics.set_value(False)

if not getattr(Reactive, "_wispsim_patched", False):
    _serialize_only_what_is_sent()
    _connect_at_pull()
    _design_only_for_stylesheets()
    _absolute_file_names_resolved_once()
    _queued_writes_always_sent()
    Reactive._wispsim_patched = True
