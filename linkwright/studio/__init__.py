"""``linkwright studio``: the interactive tool in the browser, on the same library.

`server` is the ASGI application (the page and its JSON interface, docs/studio-api.md),
`jobs` and `worker` run the long work in a warm worker process, `work` is what each job
does, and `cli` starts it all on 127.0.0.1.
"""
