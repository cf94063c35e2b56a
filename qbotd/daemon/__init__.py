"""The per-robot daemon behind ``qbotd run`` (see docs/daemon.md).

``app.Daemon`` supervises the tasks; ``machine`` holds the mode machine and the mode table
(``ModeSpec``); ``capture``, ``vision_task`` and ``control_loop`` are the data path;
``control_socket`` and ``notify`` talk to the operator and to systemd.
"""
