"""The vehicle's telemetry streams (K_E -> NED / FRD here only): one builder per message, grouped by what it
reports, each registered with its message id and default rate in `streams.STREAMS`."""
