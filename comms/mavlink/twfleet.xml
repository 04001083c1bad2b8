<?xml version="1.0"?>
<!-- twfleet's MAVLink 2 dialect: the simulator's own messages, beside the standard ones of
     common.xml. Generated into Python by pymavlink's mavgen at first import (comms/mavlink/
     dialect.py); never edit generated code. SI units and the simulator's local ENU frame
     (x east, y north, z up; heading psi from the x axis, counter-clockwise), doubles where the
     lockstep needs the exact values. IDs 42100-42199 are twfleet's. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>42</dialect>
  <enums>
    <enum name="TWFLEET_STATUS">
      <description>Outcome of an agent's control step.</description>
      <entry value="0" name="TWFLEET_STATUS_SOLVED"><description>The MPC solved; its first input is applied.</description></entry>
      <entry value="1" name="TWFLEET_STATUS_FALLBACK_TAIL"><description>The solve failed; the last solution's next input is applied.</description></entry>
      <entry value="2" name="TWFLEET_STATUS_FALLBACK_ZERO"><description>The solve failed; u = 0 is applied (Sec. 3.4).</description></entry>
    </enum>
    <enum name="TWFLEET_BOUND">
      <description>What the bounds h of an intent bound.</description>
      <entry value="0" name="TWFLEET_BOUND_COMPONENTWISE"><description>Component-wise programs (5.25): |xi_L| &lt;= h_L, |xi_l| &lt;= h_l, |xi_v| &lt;= h_v, the position error in the reference's along-track, lateral and vertical axes.</description></entry>
      <entry value="1" name="TWFLEET_BOUND_TWO_NORM"><description>2-norm programs (5.14): ||xi|| &lt;= sqrt(h), the same value in all three bound fields.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="42100" name="TWFLEET_STATE">
      <description>The exact measured state of one aircraft at control step k, world to agent.</description>
      <field type="uint32_t" name="step">Control step k.</field>
      <field type="double" name="t" units="s">Simulation time of step k.</field>
      <field type="double" name="x" units="m">ENU east.</field>
      <field type="double" name="y" units="m">ENU north.</field>
      <field type="double" name="z" units="m">ENU up (altitude above the origin).</field>
      <field type="double" name="tas" units="m/s">True air speed V.</field>
      <field type="double" name="psi" units="rad">Heading from the x axis (east), counter-clockwise.</field>
      <field type="double" name="gamma" units="rad">Path angle.</field>
      <field type="double" name="mass" units="kg">Mass.</field>
    </message>
    <message id="42101" name="TWFLEET_COMMAND">
      <description>An agent's command for [t_k, t_k + Ts), agent to world: the original inputs and the feedback-linearized input u.</description>
      <field type="uint32_t" name="step">Control step k the command is for.</field>
      <field type="double" name="thrust" units="N">Thrust T.</field>
      <field type="double" name="bank" units="rad">Bank angle phi.</field>
      <field type="double" name="gamma_or_alpha" units="rad">Simple model: path angle gamma; complex model: angle of attack alpha.</field>
      <field type="double" name="gamma_rate" units="rad/s">Simple model: commanded path-angle rate; complex model: 0.</field>
      <field type="double" name="u1" units="m/s/s">u, east.</field>
      <field type="double" name="u2" units="m/s/s">u, north.</field>
      <field type="double" name="u3" units="m/s/s">u, up.</field>
      <field type="uint8_t" name="status" enum="TWFLEET_STATUS">Outcome of the step.</field>
    </message>
    <message id="42102" name="TWFLEET_MPC_STATUS">
      <description>The agent's MPC at step k (the full horizon goes to the telemetry log).</description>
      <field type="uint32_t" name="step">Control step k.</field>
      <field type="float" name="solve_ms" units="ms">Wall time of the whole control step (wind models, MPC, inverse FL).</field>
      <field type="float" name="bound1_m" units="m">First-step bound: h_L (component-wise) or sqrt(h) (2-norm).</field>
      <field type="uint16_t" name="n_scenarios">Wind scenarios N.</field>
      <field type="uint16_t" name="cuts">Cutting planes added.</field>
      <field type="uint16_t" name="iterations">Solver iterations.</field>
      <field type="uint8_t" name="status" enum="TWFLEET_STATUS">Outcome of the step.</field>
    </message>
    <message id="42103" name="TWFLEET_TW">
      <description>One Target Window of an aircraft's plan.</description>
      <field type="double" name="t" units="s">Time the TW centre is crossed.</field>
      <field type="double" name="x" units="m">Centre, ENU east.</field>
      <field type="double" name="y" units="m">Centre, ENU north.</field>
      <field type="double" name="z" units="m">Centre, ENU up.</field>
      <field type="float" name="half_width" units="m">Half width.</field>
      <field type="float" name="half_height" units="m">Half height.</field>
      <field type="uint8_t" name="index">TW index, 1-based.</field>
      <field type="uint8_t" name="count">TWs in the plan.</field>
    </message>
    <message id="42104" name="TWFLEET_INTENT">
      <description>An aircraft's intent at control step k, agent to world, forwarded by the world to the aircraft within ADS-B range at step k+1: the header of the horizon whose positions and bounds follow in ceil(M / 6) TWFLEET_INTENT_PATH messages of the same step, and the next TW of its plan. Signed by the agent; receivers accept it only from the system id of the aircraft it claims, and only with every path message.</description>
      <field type="uint32_t" name="icao_address">ICAO address of the aircraft the intent is of (as in its ADSB_VEHICLE).</field>
      <field type="uint32_t" name="step">Control step k the intent was made at.</field>
      <field type="double" name="t" units="s">Simulation time of step k.</field>
      <field type="double" name="ts" units="s">Control period Ts: the horizon's positions are at t + i Ts, i = 1..M.</field>
      <field type="uint16_t" name="horizon">Horizon length M: the steps the path messages carry.</field>
      <field type="uint8_t" name="bound_kind" enum="TWFLEET_BOUND">What the bounds bound.</field>
      <field type="float" name="bound1_along" units="m">First-step bound h_L (component-wise) or sqrt(h) (2-norm); NaN when the MPC gave none.</field>
      <field type="float" name="bound1_lateral" units="m">First-step bound h_l (component-wise) or sqrt(h) (2-norm).</field>
      <field type="float" name="bound1_vertical" units="m">First-step bound h_v (component-wise) or sqrt(h) (2-norm).</field>
      <field type="uint8_t" name="tw_index">1-based index in the plan of the next TW (the first whose time is after t); 0: none left.</field>
      <field type="double" name="tw_t" units="s">Time the next TW's centre is to be crossed (0 when none).</field>
      <field type="double" name="tw_x" units="m">Next TW centre, ENU east.</field>
      <field type="double" name="tw_y" units="m">Next TW centre, ENU north.</field>
      <field type="double" name="tw_z" units="m">Next TW centre, ENU up.</field>
      <extensions/>
      <field type="uint8_t" name="resolutions">TWFLEET_RESOLUTION messages of the same step that follow the path messages: the conflicts the aircraft is resolving (0 for a sender without the field).</field>
    </message>
    <message id="42105" name="TWFLEET_INTENT_PATH">
      <description>Up to 6 horizon steps of an intent (a MAVLink 2 payload holds at most 255 bytes): the predicted positions at t + i Ts, i = first..first + count - 1 ((3.32) with the MPC's u and the mean scenario wind), and the bounds h on the position error there. Entries past count are 0.</description>
      <field type="uint32_t" name="icao_address">ICAO address of the aircraft the intent is of.</field>
      <field type="uint32_t" name="step">Control step k the intent was made at.</field>
      <field type="uint16_t" name="first">Horizon index i (1-based) of the first entry.</field>
      <field type="uint8_t" name="count">Entries used, 1..6.</field>
      <field type="double[6]" name="x" units="m">Predicted position, ENU east.</field>
      <field type="double[6]" name="y" units="m">Predicted position, ENU north.</field>
      <field type="double[6]" name="z" units="m">Predicted position, ENU up.</field>
      <field type="float[6]" name="h_along" units="m">Bound h_L (component-wise) or sqrt(h) (2-norm); NaN when the MPC gave none.</field>
      <field type="float[6]" name="h_lateral" units="m">Bound h_l (component-wise) or sqrt(h) (2-norm).</field>
      <field type="float[6]" name="h_vertical" units="m">Bound h_v (component-wise) or sqrt(h) (2-norm).</field>
    </message>
    <message id="42106" name="TWFLEET_RESOLUTION">
      <description>One conflict an aircraft is resolving at control step k (avoidance "mpc"), part of its intent: the separating half-space it keeps against the intruder, so that the intruder keeps to the other side: it resolves the same conflict, over the same window, and adopts -n when this resolution began first, or at the same time with the smaller callsign.</description>
      <field type="uint32_t" name="icao_address">ICAO address of the aircraft the intent is of.</field>
      <field type="uint32_t" name="step">Control step k the intent was made at.</field>
      <field type="uint32_t" name="intruder_icao">ICAO address of the aircraft it separates from.</field>
      <field type="double" name="t" units="s">Simulation time the resolution began.</field>
      <field type="double" name="t_in" units="s">Simulation time the conflict window begins (the first predicted sample in conflict).</field>
      <field type="double" name="t_out" units="s">Simulation time the conflict window ends.</field>
      <field type="float" name="nx">Unit normal of the half-space, pointing from the intruder to the own side, ENU east.</field>
      <field type="float" name="ny">Unit normal, ENU north.</field>
      <field type="float" name="nz">Unit normal, ENU up (+-1 for a vertical half-space).</field>
      <field type="double" name="offset" units="m">The pair's plane: n . p = offset + offset_rate (tau - t_k) at time tau, t_k the intent's time; the sender keeps n . p at least half the minimum (plus the intruder's bound) above it, the intruder as far below.</field>
      <field type="float" name="offset_rate" units="m/s">Rate of the plane's offset.</field>
    </message>
  </messages>
</mavlink>
