"""Network codecs of the firmware port: WebSocket packets and text commands, ESP-NOW frames."""
