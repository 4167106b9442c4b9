"""wetdem's workers: processes that claim jobs from the service's queue and run the engine.

May import `engine` and `service.queue/models/settings` (design.md); built by the
service issue.
"""
