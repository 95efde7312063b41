"""The live page: a map and strip charts of the running service, in the browser.

`state` (pure: what the page shows, bounded), `feed` (the service's observer that fills
it), `server` (HTTP and Server-Sent Events on the service's event loop, standard library
only), `blueos` (the /register_service answer), `view` (the three put together for one
service), and `static/` (the page: HTML, JS, CSS, installed as package data, no CDN).
"""
