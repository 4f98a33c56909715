"""`camnet ui`: the operator's live page of a network (docs/ui.md). `camnet.ui.model` makes what the page
shows from the daemons' status replies; `camnet.ui.server` polls the daemons over Zenoh and serves the page
(`static/`) with its updates by Server-Sent Events."""
