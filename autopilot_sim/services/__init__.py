"""A boat's MAVLink microservices, one module each (as MAVSDK has one plugin per service).

Each service is a small class that keeps only its own state and sees the boat through the
narrow `vehicle.Vehicle` interface; `RoverAutopilot` composes them and routes every incoming
message id and command id to the service that serves it (`Service.HANDLERS`, `COMMANDS`: one
routing table for every boat, built once).

| module | microservice |
|---|---|
| `commands.py` | COMMAND_LONG / COMMAND_INT, SET_MODE |
| `guided.py` | GUIDED setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT) |
| `mission_protocol.py` | mission upload, download, clear and current item |
| `parameters.py` | PARAM_REQUEST_LIST / _READ, PARAM_SET |
| `stream_config.py` | telemetry rates: SET/GET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM |
| `signing.py` | MAVLink 2 signing: SETUP_SIGNING, the signature check |
| `file_transfer.py` | FILE_TRANSFER_PROTOCOL (the server is `autopilot_sim.ftp`) |
| `failsafes.py` | the GCS (HEARTBEAT), EKF and battery failsafes |
"""
