"""The graph's conventions (docs/interfaces.md): topic names, QoS per topic, message codecs."""
