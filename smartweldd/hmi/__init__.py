"""The operator HMI in the browser (``smartweldd hmi``): a Zenoh client of the cell and an HTTP + WebSocket
server for one page.

- :mod:`.buttons`  which buttons apply in a state, read from the cell state machine's table (pure)
- :mod:`.view`     the program as the page draws it: move paths, workpieces, speed, J6 margin (pure)
- :mod:`.history`  the recent demonstrations of ``daemon.data_dir`` (files only)
- :mod:`.bridge`   the Zenoh side: one client, reconnected by itself, fanned out to every open page
- :mod:`.server`   the aiohttp application: the page, its WebSocket, the history's files
- ``static/``      the page: plain HTML, CSS and hand-written JavaScript (no CDN, no build step)
"""
