<?xml version="1.0"?>
<!-- The balance robot's MAVLink 2 dialect. Source of protocol/generated/balancebot.py:
     regenerate with `python -m protocol.generate`. Ids are chosen outside 0-255 and the
     ranges of common (300-10000) and ardupilotmega (11000-11999), and clear of every
     other dialect pymavlink ships. -->
<mavlink>
  <include>common.xml</include>
  <dialect>44</dialect>
  <enums>
    <enum name="BALANCE_MODE">
      <description>Operating mode of the balance robot (BALANCE_STATE.mode, and the low byte of HEARTBEAT.custom_mode, whose bits 16-31 carry the same mode as a PX4 main and sub mode).</description>
      <entry value="0" name="BALANCE_MODE_IDLE"><description>Motors off.</description></entry>
      <entry value="1" name="BALANCE_MODE_STARTUP"><description>Motors off while the Kalman filter converges and the gyro bias is calibrated; balance follows.</description></entry>
      <entry value="2" name="BALANCE_MODE_BALANCE"><description>Upright and balance at a held position (position loop on).</description></entry>
      <entry value="3" name="BALANCE_MODE_DRIVE"><description>Drive along a moving, speed- and acceleration-limited position reference.</description></entry>
      <entry value="4" name="BALANCE_MODE_GOTO"><description>Go to a set position along a shaped reference.</description></entry>
      <entry value="5" name="BALANCE_MODE_PITCH"><description>Track a pitch reference with the position loop off (the paper's theta_ref mode).</description></entry>
      <entry value="6" name="BALANCE_MODE_MANUAL"><description>Driven by MANUAL_CONTROL (the RF remote).</description></entry>
      <entry value="7" name="BALANCE_MODE_FALLEN"><description>Tilt limit exceeded: motors cut until a balance command once upright.</description></entry>
      <entry value="8" name="BALANCE_MODE_SYSID"><description>Balancing with a chirp added to one reference, for system identification (MAV_CMD_BALANCE_SYSID); back to BALANCE when done or aborted.</description></entry>
      <entry value="9" name="BALANCE_MODE_MISSION"><description>Following the stored mission: turn towards each waypoint, drive to it (HEARTBEAT only: BALANCE_STATE.mode carries the motion it is made of).</description></entry>
      <entry value="10" name="BALANCE_MODE_RTL"><description>Returning to the start point (HEARTBEAT only, as MISSION).</description></entry>
    </enum>
    <enum name="BALANCE_STATE_FLAGS" bitmask="true">
      <description>Status bits of BALANCE_STATE.</description>
      <entry value="1" name="BALANCE_STATE_FLAGS_MOTORS_ON"><description>Motor torque is applied.</description></entry>
      <entry value="2" name="BALANCE_STATE_FLAGS_SATURATED"><description>The torque demand exceeded the actuator limit this tick.</description></entry>
      <entry value="4" name="BALANCE_STATE_FLAGS_ACCEL_COMPENSATED"><description>The accelerometer angle has the robot's own acceleration removed.</description></entry>
      <entry value="8" name="BALANCE_STATE_FLAGS_TURNING"><description>The yaw reference is moving.</description></entry>
      <entry value="16" name="BALANCE_STATE_FLAGS_GCS_LOST"><description>No ground-station heartbeat within FS_GCS_TIMEOUT.</description></entry>
    </enum>
    <enum name="BALANCE_SYSID_AXIS">
      <description>The reference a SYSID chirp is added to.</description>
      <entry value="1" name="BALANCE_SYSID_AXIS_PITCH"><description>The pitch reference (magnitude in deg).</description></entry>
      <entry value="2" name="BALANCE_SYSID_AXIS_POSITION"><description>The position reference (magnitude in m).</description></entry>
      <entry value="3" name="BALANCE_SYSID_AXIS_YAW"><description>The yaw reference (magnitude in deg).</description></entry>
    </enum>
    <enum name="BALANCE_LINE_SOURCE">
      <description>Where the robot's knowledge of its line's byte rate comes from (BALANCE_LINK.source).</description>
      <entry value="0" name="BALANCE_LINE_SOURCE_NONE"><description>Not known: no budget is kept (a network link), unless RADIO_STATUS slows the streams.</description></entry>
      <entry value="1" name="BALANCE_LINE_SOURCE_BAUD"><description>The serial line's baud rate: baud / 10 bytes a second each way.</description></entry>
      <entry value="2" name="BALANCE_LINE_SOURCE_PARAM"><description>The TEL_LINE_RATE parameter (a radio bridge the robot cannot see).</description></entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="44100" name="MAV_CMD_BALANCE_BALANCE" hasLocation="false" isDestination="false">
        <description>Stand up and hold balance at the current position (the paper's "upright and balance").</description>
        <param index="1">Reserved (0)</param>
      </entry>
      <entry value="44101" name="MAV_CMD_BALANCE_STOP" hasLocation="false" isDestination="false">
        <description>Motors off.</description>
        <param index="1">Reserved (0)</param>
      </entry>
      <entry value="44102" name="MAV_CMD_BALANCE_DRIVE" hasLocation="false" isDestination="false">
        <description>Drive along a speed- and acceleration-limited position reference.</description>
        <param index="1" label="Speed" units="m/s">Signed speed: positive forward, negative back.</param>
        <param index="2" label="Distance" units="m" minValue="0">Distance to cover, then hold; 0 drives until the next command.</param>
      </entry>
      <entry value="44103" name="MAV_CMD_BALANCE_TURN" hasLocation="false" isDestination="false">
        <description>Turn on the spot or while driving (PI rotation loop).</description>
        <param index="1" label="Angle" units="deg">Angle to turn: positive left (counter-clockwise seen from above).</param>
        <param index="2" label="Rate" units="deg/s" minValue="0">Turn rate; 0 uses the default.</param>
      </entry>
      <entry value="44104" name="MAV_CMD_BALANCE_GOTO" hasLocation="false" isDestination="false">
        <description>Go to position x_ref along a shaped reference (PD position loop).</description>
        <param index="1" label="X" units="m">Target position along the track.</param>
        <param index="2" label="Speed" units="m/s" minValue="0">Speed limit; 0 uses the default.</param>
      </entry>
      <entry value="44105" name="MAV_CMD_BALANCE_PITCH" hasLocation="false" isDestination="false">
        <description>Track a pitch reference with the position loop off (the paper's theta_ref mode).</description>
        <param index="1" label="Pitch" units="deg">Pitch reference, positive leaning forward.</param>
      </entry>
      <entry value="44106" name="MAV_CMD_BALANCE_PUSH" hasLocation="false" isDestination="false">
        <description>Simulator only: push the body horizontally.</description>
        <param index="1" label="Force" units="N">Force at the body's centre of mass, positive forward.</param>
        <param index="2" label="Duration" units="s" minValue="0">How long the force acts.</param>
      </entry>
      <entry value="44107" name="MAV_CMD_BALANCE_RESET" hasLocation="false" isDestination="false">
        <description>Simulator only: stand the robot upright again and hold it still, motors off, as a person's hands do with a real robot; balance follows with MAV_CMD_BALANCE_BALANCE. Refused while the motors are on.</description>
        <param index="1" label="Tilt" units="deg">Tilt to hold it at, positive leaning forward (0: upright; NaN: 0).</param>
      </entry>
      <entry value="44110" name="MAV_CMD_BALANCE_SYSID" hasLocation="false" isDestination="false">
        <description>While balancing and holding: add a logarithmic chirp with a fade-in and a fade-out to one reference (SYSID mode), as ArduPilot's SystemId mode does; BALANCE_SYSID reports what was injected. Any other command, MANUAL_CONTROL off centre, or a tilt beyond SID_TILT_MAX aborts it. A NaN parameter takes its SID_ parameter.</description>
        <param index="1" label="Axis" enum="BALANCE_SYSID_AXIS">Reference to excite (SID_AXIS).</param>
        <param index="2" label="Magnitude">Chirp amplitude: deg for pitch and yaw, m for position (SID_MAGNITUDE).</param>
        <param index="3" label="Start" units="Hz">Frequency at the start of the sweep (SID_F_START_HZ).</param>
        <param index="4" label="Stop" units="Hz">Frequency at the end of the sweep (SID_F_STOP_HZ).</param>
        <param index="5" label="Sweep" units="s">Duration of the sweep at full amplitude (SID_T_REC).</param>
        <param index="6" label="Fade in" units="s">Time to full amplitude before the sweep (SID_T_FADE_IN).</param>
        <param index="7" label="Fade out" units="s">Time back to zero after the sweep (SID_T_FADE_OUT).</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="44000" name="BALANCE_STATE">
      <description>Estimator and controller state at the control loop rate: the Kalman filter's input, measurement, estimate and covariance, references and torques.</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot.</field>
      <field type="float" name="accel_pitch" units="rad">Accelerometer angle: the filter's measurement (compensated when the flag says so).</field>
      <field type="float" name="gyro_rate" units="rad/s">Gyro pitch rate: the filter's input.</field>
      <field type="float" name="pitch" units="rad">Filtered pitch theta, positive leaning forward.</field>
      <field type="float" name="pitch_rate" units="rad/s">Pitch rate used by the controller (gyro less the estimated bias).</field>
      <field type="float" name="gyro_bias" units="rad/s">Estimated gyro bias.</field>
      <field type="float" name="cov_angle" units="rad^2">Filter covariance P[0][0].</field>
      <field type="float" name="cov_angle_bias" units="rad^2/s">Filter covariance P[0][1].</field>
      <field type="float" name="cov_bias" units="rad^2/s^2">Filter covariance P[1][1].</field>
      <field type="float" name="innovation" units="rad">Filter innovation z - H x-.</field>
      <field type="float" name="innovation_var" units="rad^2">Innovation variance S.</field>
      <field type="float" name="pitch_ref" units="rad">Pitch reference theta_ref.</field>
      <field type="float" name="x" units="m">Position from the wheel encoders.</field>
      <field type="float" name="x_ref" units="m">Position reference.</field>
      <field type="float" name="velocity" units="m/s">Velocity from the wheel encoders.</field>
      <field type="float" name="yaw" units="rad">Yaw from the wheel encoders, positive left.</field>
      <field type="float" name="yaw_ref" units="rad">Yaw reference.</field>
      <field type="float" name="torque_left" units="N.m">Left wheel torque applied.</field>
      <field type="float" name="torque_right" units="N.m">Right wheel torque applied.</field>
      <field type="uint8_t" name="mode" enum="BALANCE_MODE">Operating mode.</field>
      <field type="uint8_t" name="flags" enum="BALANCE_STATE_FLAGS" display="bitmask">Status bits.</field>
      <extensions/>
      <field type="float" name="torque_demand_left" units="N.m">Left wheel torque the controller asked for, before the motors' limits (torque_left is what they delivered).</field>
      <field type="float" name="torque_demand_right" units="N.m">Right wheel torque the controller asked for, before the motors' limits.</field>
      <field type="float" name="north" units="m">Estimated position north of the start, dead reckoned from the encoders' speed and yaw (LOCAL_POSITION_NED.x).</field>
      <field type="float" name="east" units="m">Estimated position east of the start (LOCAL_POSITION_NED.y).</field>
    </message>
    <message id="44001" name="BALANCE_TRUTH">
      <description>Simulator only: the plant's true state.</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot.</field>
      <field type="float" name="theta" units="rad">True pitch, positive leaning forward.</field>
      <field type="float" name="theta_dot" units="rad/s">True pitch rate.</field>
      <field type="float" name="x" units="m">True position.</field>
      <field type="float" name="x_dot" units="m/s">True velocity.</field>
      <field type="float" name="yaw" units="rad">True yaw, positive left.</field>
      <field type="float" name="yaw_rate" units="rad/s">True yaw rate.</field>
      <field type="float" name="gyro_bias" units="rad/s">True gyro bias.</field>
      <field type="float" name="push_force" units="N">External push acting on the body.</field>
      <extensions/>
      <field type="float" name="north" units="m">True axle position north of the start (yaw 0 faces north).</field>
      <field type="float" name="east" units="m">True axle position east of the start.</field>
    </message>
    <message id="44002" name="BALANCE_SENSORS">
      <description>Raw sensor readings at the control loop rate.</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot.</field>
      <field type="float" name="accel_x" units="m/s/s">Specific force along the body's forward axis.</field>
      <field type="float" name="accel_z" units="m/s/s">Specific force along the body's up axis.</field>
      <field type="float" name="gyro_pitch" units="rad/s">Gyro pitch rate, positive leaning forward.</field>
      <field type="float" name="gyro_yaw" units="rad/s">Gyro yaw rate, positive left.</field>
      <field type="int32_t" name="enc_left">Left wheel encoder count.</field>
      <field type="int32_t" name="enc_right">Right wheel encoder count.</field>
    </message>
    <message id="44003" name="BALANCE_LOOP">
      <description>Control loop timing statistics since the last report.</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot.</field>
      <field type="float" name="rate" units="Hz">Loop rate set (LOOP_RATE).</field>
      <field type="float" name="period_mean" units="us">Mean measured period.</field>
      <field type="float" name="period_err_p99" units="us">99th percentile of |period - nominal|.</field>
      <field type="float" name="period_err_max" units="us">Largest |period - nominal|.</field>
      <field type="float" name="load" units="%">Share of the period spent working.</field>
      <field type="uint32_t" name="ticks">Loop ticks since boot.</field>
      <field type="uint32_t" name="overruns">Ticks that started after their deadline since boot.</field>
    </message>
    <message id="44020" name="BALANCE_SYSID">
      <description>What the SYSID mode injects, at the control loop rate while it runs (at the tick of the BALANCE_STATE with the same time_usec).</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot.</field>
      <field type="float" name="elapsed" units="s">Time since the chirp started (fade-in included).</field>
      <field type="float" name="frequency" units="Hz">The chirp's frequency now.</field>
      <field type="float" name="envelope">The chirp's amplitude envelope, 0 .. 1.</field>
      <field type="float" name="injected">What is added to the reference: rad for pitch and yaw, m for position.</field>
      <field type="uint8_t" name="axis" enum="BALANCE_SYSID_AXIS">The reference excited.</field>
    </message>
    <message id="44010" name="BALANCE_FILTER_INPUTS">
      <description>Exactly what the robot's Kalman filter consumed on up to ten consecutive control ticks: the gyro rate (its input) and the accelerometer angle (its measurement) of each. Sent when BALANCE_STATE is slower than the loop, so that a ground station can replay the filter tick by tick from the nearest BALANCE_STATE (its state and covariance). A batch holds ticks of one mode and one set of KF_ parameters: it ends early at a mode change or a parameter change, and the robot sends BALANCE_STATE on every tick whose mode differs from the previous tick's.</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot of the batch's first tick; tick k is at time_usec + k / LOOP_RATE.</field>
      <field type="float[10]" name="gyro_rate" units="rad/s">Gyro pitch rate of each tick: the filter's input (as BALANCE_STATE.gyro_rate).</field>
      <field type="float[10]" name="accel_pitch" units="rad">Accelerometer angle of each tick: the filter's measurement (as BALANCE_STATE.accel_pitch).</field>
      <field type="uint8_t" name="count">Ticks in this batch (1 to 10); the arrays' later entries are 0.</field>
      <field type="uint8_t" name="mode" enum="BALANCE_MODE">Operating mode of the batch's ticks.</field>
    </message>
    <message id="44040" name="BALANCE_LINK">
      <description>The robot's line, once a second: the byte rate it keeps to, what it sent over the last second of its own clock, and what each telemetry stream was asked for and is granted. Streams are slowed alike to fit their share of the line, and by ArduPilot's RADIO_STATUS back-off.</description>
      <field type="uint64_t" name="time_usec" units="us">Time since robot boot.</field>
      <field type="float" name="line_rate" units="B/s">Bytes a second the line carries each way (0: not known).</field>
      <field type="float" name="budget" units="B/s">Of which the telemetry streams may use (0: no budget kept).</field>
      <field type="float" name="used" units="B/s">Bytes the robot sent over the last second, all messages.</field>
      <field type="float" name="telemetry" units="B/s">Of which the telemetry streams.</field>
      <field type="uint32_t[10]" name="stream_id">Message id of each stream (0: no stream in this slot).</field>
      <field type="float[10]" name="asked" units="Hz">Rate each stream was asked for (TEL_ parameters, SET_MESSAGE_INTERVAL; 0: off).</field>
      <field type="float[10]" name="granted" units="Hz">Rate each stream is granted on this line (0: off).</field>
      <field type="uint32_t" name="held_back">Times since boot a due stream message waited a tick because the line was full.</field>
      <field type="uint16_t" name="slowdown" units="ms">Added to every stream's interval after RADIO_STATUS reports a filling radio buffer.</field>
      <field type="uint8_t" name="source" enum="BALANCE_LINE_SOURCE">Where line_rate comes from.</field>
      <field type="uint8_t" name="txbuf" units="%">The radio's free buffer in its last RADIO_STATUS (255: none received).</field>
      <extensions/>
      <field type="float" name="log_data" units="B/s">Bytes of LOG_DATA the robot sent over the last second while a log download runs (0: none runs). While one runs, on a line whose rate is known, the streams are reduced to what the link needs and budget says to how much.</field>
    </message>
  </messages>
</mavlink>
