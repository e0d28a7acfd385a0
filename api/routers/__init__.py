"""The HTTP routes, one router per resource (:func:`api.app.create_app` includes them all)."""
