"""The decluttering service (`evonerf serve`): Evo-NeRF and Rad-Net behind an HTTP API for a real robot.

`app` holds the API and the background trainer, `session` one robot's table and what is kept of it on disk,
`page` the page a person watches; `evonerf.client` is the Python client.
"""
