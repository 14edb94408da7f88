"""One file per panel. A widget reads ``ui.ctl.state`` and controller results and calls controller
intents; it never calls torch or GL (the map texture arrives as a GL id drawn by the app)."""
