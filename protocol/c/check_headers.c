/* A check of the dialect's C headers (`make c-headers`): a robot's firmware packs its
 * messages with them. Packs a HEARTBEAT, a BALANCE_STATE and a BALANCE_LINK as the robot
 * (system 1, component 1) would, parses each back byte by byte with the headers' own
 * parser (which checks the checksum and its CRC_EXTRA), and writes the frames to stdout
 * so that a second implementation (pymavlink, tests/protocol/test_c_headers.py) can
 * decode them. Exit status 0 when every frame parsed back the same. */
#include <stdio.h>
#include <string.h>

#include "balancebot/mavlink.h"

static int parse_back(const uint8_t *buf, uint16_t len, uint32_t want_id) {
    mavlink_message_t msg;
    mavlink_status_t status;
    memset(&status, 0, sizeof(status));
    for (uint16_t i = 0; i < len; i++) {
        if (mavlink_frame_char_buffer(&msg, &status, buf[i], &msg, &status) == MAVLINK_FRAMING_OK) {
            return msg.msgid == want_id && i == len - 1 ? 0 : 1;
        }
    }
    return 1;
}

static int emit(const mavlink_message_t *msg) {
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    uint16_t len = mavlink_msg_to_send_buffer(buf, msg);
    if (parse_back(buf, len, msg->msgid) != 0) {
        fprintf(stderr, "message %u did not parse back\n", (unsigned)msg->msgid);
        return 1;
    }
    return fwrite(buf, 1, len, stdout) == len ? 0 : 1;
}

int main(void) {
    mavlink_message_t msg;
    int failed = 0;

    mavlink_msg_heartbeat_pack(1, 1, &msg, MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC,
                               MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, BALANCE_MODE_BALANCE,
                               MAV_STATE_ACTIVE);
    failed |= emit(&msg);

    mavlink_balance_state_t state;
    memset(&state, 0, sizeof(state));
    state.time_usec = 1234567;
    state.accel_pitch = 0.0125f;
    state.gyro_rate = -0.25f;
    state.pitch = 0.01f;
    state.x = 0.5f;
    state.x_ref = 0.75f;
    state.torque_left = 1.5f;
    state.torque_right = -1.5f;
    state.mode = BALANCE_MODE_GOTO;
    state.flags = BALANCE_STATE_FLAGS_MOTORS_ON;
    mavlink_msg_balance_state_encode(1, 1, &msg, &state);
    failed |= emit(&msg);

    uint32_t ids[10] = {MAVLINK_MSG_ID_BALANCE_STATE, MAVLINK_MSG_ID_ATTITUDE};
    float asked[10] = {200.0f, 10.0f};
    float granted[10] = {35.5f, 1.75f};
    mavlink_msg_balance_link_pack(1, 1, &msg, 1234567, 5760.0f, 4032.0f, 4100.0f, 3900.0f, ids,
                                  asked, granted, 3, 40, BALANCE_LINE_SOURCE_BAUD, 87, 9350.0f);
    failed |= emit(&msg);

    return failed;
}
