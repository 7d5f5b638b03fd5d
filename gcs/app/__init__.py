"""``gcs app``: the whole field workflow in one local window.

One asyncio process serves a local web page (aiohttp) and holds the MAVSDK link and its
telemetry on the same event loop; CPU work (target extraction, planning) runs in spawned worker
processes so neither the page nor the vehicle link ever waits for it. Everything the app does
lands in the site folder in the CLI's formats (``mission.toml``, ``plans/NAME/``, flight logs,
photos), so the CLI can re-run exactly what the app did and reopening the folder restores the
state. Modules: :mod:`.site` (site folder, mission form ↔ TOML), :mod:`.jobs` (worker-process
functions), :mod:`.vehicle` (link, telemetry, upload, fly, download), :mod:`.view3d` (meshcat),
:mod:`.server` (routes, websocket, security). See docs/app.md.
"""
