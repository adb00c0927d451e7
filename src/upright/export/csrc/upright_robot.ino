/* upright_robot.ino — part of upright (src/upright/export/csrc), the same in every export;
 * what differs (the robot, its rate, pins, ranges, telemetry) is in upright_board.h, which
 * the export writes beside it. Read that file's first lines for what this sketch runs.
 * MPU-6050 -> estimator -> controller -> H-bridge, the loop from upright_loop.c.
 * Hold the robot upright and still while it starts: the gyro is calibrated then.
 * Units SI inside; theta > 0 leans the body towards -x; a positive duty drives towards +x. */
#include <Arduino.h>
#include <Wire.h>
#include <math.h>
#include "upright_board.h"
#include "upright_loop.h"
#if UP_TURNING
#include "upright_command.h"
#endif
#include "upright_telemetry.h"
#include "upright_experiment.h"

static const uint8_t IMU_ADDRESS = UP_IMU_ADDRESS;
static const int FWD_AXIS = UP_FWD_AXIS, UP_AXIS = UP_UP_AXIS, PITCH_AXIS = UP_PITCH_AXIS;
static const float FWD_SIGN = UP_FWD_SIGN, UP_SIGN = UP_UP_SIGN, PITCH_SIGN = UP_PITCH_SIGN;
/* m/s^2 and rad/s per LSB, at the ranges upright_board.h sets */
static const float ACCEL_SCALE = 9.80665f / UP_ACCEL_LSB;
static const float GYRO_SCALE = (float)(M_PI / 180.0) / UP_GYRO_LSB;
static const int CALIBRATION_SAMPLES = UP_CALIBRATION_SAMPLES;
/* encoders [A, B], motors [forward, backward, pwm]; channel A on an interrupt pin, each pwm
   on a PWM pin */
static const uint8_t ENC_L_A = UP_ENC_L_A, ENC_L_B = UP_ENC_L_B;
static const uint8_t ENC_R_A = UP_ENC_R_A, ENC_R_B = UP_ENC_R_B;
static const float RAD_PER_COUNT = UP_RAD_PER_COUNT;
static const uint8_t MOTOR_PINS[2][3] = {{UP_MOTOR_L}, {UP_MOTOR_R}};  /* forward, backward, pwm */
static const float MOTOR_SIGN[2] = {1.0f, -1.0f};  /* the right motor is mirrored */
static const uint8_t BATTERY_PIN = UP_BATTERY_PIN;
static const float BATTERY_VOLTS_PER_COUNT = UP_BATTERY_VOLTS_PER_COUNT;  /* 0: not measured */
static const unsigned long PERIOD_US = UP_PERIOD_US;
static const unsigned long MAX_LATE_US = 2UL * PERIOD_US;  /* the watchdog's limit */
static const unsigned long SENSOR_TIMEOUT_US = UP_SENSOR_TIMEOUT_US;  /* no IMU: stop */
static const unsigned long WIRE_TIMEOUT_US = 1000UL;  /* one I2C wait; a 14-byte read is 0.4 ms */
#ifdef UP_PIL  /* the processor-in-the-loop build: the loop's phases marked for the cycle count,
                 the step's inputs and outputs kept where the simulator reads them */
#define UP_MARK(v) (GPIOR0 = (uint8_t)(v))
volatile float up_pil_y[UP_NY], up_pil_battery, up_pil_out[2];
#define UP_PIL_INPUT() do { int i_; for (i_ = 0; i_ < UP_NY; ++i_) up_pil_y[i_] = (float)y[i_]; \
                            up_pil_battery = battery; } while (0)
#define UP_PIL_OUTPUT(a, b) (up_pil_out[0] = (float)(a), up_pil_out[1] = (float)(b))
#else
#define UP_MARK(v) ((void)0)
#define UP_PIL_INPUT() ((void)0)
#define UP_PIL_OUTPUT(a, b) ((void)0)
#endif

static up_state loop_state;
static float gyro_bias[3];
static volatile long counts_left, counts_right;
static unsigned long next_deadline, last_reading;
static bool stopped;

static const unsigned long COMMAND_TIMEOUT_US = UP_COMMAND_TIMEOUT_US;
#if defined(UP_RETUNE) && !UP_TURNING
static char line[64];  /* "gains K1 K2 K3 K4", the longest line, fits */
static const int RETUNE_TICKS = (int)(0.5 / UP_DT + 0.5);  /* new gains over half a second */
#else
static char line[48];
#endif
static unsigned int line_length;
#if UP_TURNING
static double command[2];  /* [speed m/s, yaw_rate rad/s] */
static unsigned long last_command;
#else
static double balance_speed, balance_amplitude;  /* the experiment's */
static unsigned long last_balance;
static bool balance_experiment;  /* a "balance" line came: it drives, excited */
static up_real reference[4];     /* what the state feedback regulates to meanwhile */
static unsigned long excitation_state = 12345UL;
static float excitation_sign = 1.0f;

/* the excitation: +-amplitude, its sign flipped with probability 0.1 a tick (an LCG) */
static float excitation(void) {
    excitation_state = excitation_state * 1103515245UL + 12345UL;
    if (((excitation_state >> 16) & 0x7FFFUL) % 10UL == 0UL) excitation_sign = -excitation_sign;
    return excitation_sign * (float)balance_amplitude;
}
#endif
static double experiment_duty;
static unsigned long last_duty;
static bool experimenting;  /* a "duty" line came: the loop is open, the duty is the host's */

/* the serial port's complete lines, without waiting: "duty D" opens the loop for an
   identification experiment; else "speed yaw_rate" is the turning robot's command and
   "balance V A" the balancing robot's experiment */
static void read_serial(void) {
#if defined(UP_RETUNE) && !UP_TURNING
    double gains_line[4];  /* a "gains" line's (on the stack: the Uno's RAM is short) */
#endif
    while (Serial.available() > 0) {
        int c = Serial.read();
        if (c == '\n') {
            line[line_length] = '\0';
            if (up_parse_duty(line, &experiment_duty)) {
                experimenting = true;
                last_duty = micros();
            }
#if UP_TURNING
            else if (up_parse_command(line, command)) last_command = micros();
#else
            else if (up_parse_balance(line, &balance_speed, &balance_amplitude)) {
                balance_experiment = true;
                last_balance = micros();
            }
#ifdef UP_RETUNE
            else if (up_parse_gains(line, gains_line)) {  /* refused: PID, or non-finite */
                up_real k[4];
                int n;
                for (n = 0; n < 4; ++n) k[n] = (up_real)gains_line[n];
                (void)up_retune(&loop_state, k, RETUNE_TICKS);
            }
#endif
#endif
            line_length = 0;
        } else if (line_length + 1 < sizeof line) {
            line[line_length++] = (char)c;
        } else {
            line_length = 0;  /* too long: not a command */
        }
    }
#if UP_TURNING
    if ((unsigned long)(micros() - last_command) > COMMAND_TIMEOUT_US)
        command[0] = command[1] = 0.0;  /* no command: stop, balancing */
#endif
    if (experimenting && (unsigned long)(micros() - last_duty) > COMMAND_TIMEOUT_US)
        experiment_duty = 0.0;  /* the host went quiet: the motors stop */
#if !UP_TURNING
    if (balance_experiment && (unsigned long)(micros() - last_balance) > COMMAND_TIMEOUT_US)
        balance_speed = balance_amplitude = 0.0;  /* quiet host: it stops where it is */
#endif
}

static const unsigned int TELEMETRY_EVERY = UP_TELEMETRY_EVERY;  /* ticks between lines; 0: none */
static unsigned int telemetry_tick;
static unsigned long telemetry_dropped;  /* lines left out: the last one still going out */
static char telemetry_text[192];         /* the line going out, a piece a tick */
static int telemetry_length, telemetry_sent;

/* as much of the line going out as the port's buffer has room for now (its 64 bytes hold
   less than a line): the loop never waits on the serial port */
static void telemetry_drain(void) {
    int room, n = telemetry_length - telemetry_sent;
    if (n <= 0) return;
    room = Serial.availableForWrite();
    if (n > room) n = room;
    if (n > 0) {
        Serial.write((const uint8_t *)telemetry_text + telemetry_sent, (size_t)n);
        telemetry_sent += n;
    }
}

/* every TELEMETRY_EVERY ticks, one CSV line (UP_TELEMETRY_HEADER) of that tick's values,
   unless the last is still being written or going out; TELEMETRY_FIELDS of its fields
   formatted a tick (a field costs an AVR some 5,000 cycles: spread over the ticks between
   two lines, one left for the line to go out) */
static const int TELEMETRY_FIELDS = UP_TELEMETRY_FIELDS;
static float telemetry_values[UP_NY + UP_DUTIES], telemetry_battery;
static unsigned long telemetry_time;
static int telemetry_field = -1;  /* the next field to format; -1: none */

static void telemetry(const up_real *y, const up_real *duty, float battery) {
    int i, n = UP_NY + UP_DUTIES;
    if (TELEMETRY_EVERY != 0U && ++telemetry_tick >= TELEMETRY_EVERY) {
        telemetry_tick = 0U;
        if (telemetry_field >= 0 || telemetry_sent < telemetry_length) {
            ++telemetry_dropped;
        } else {
            for (i = 0; i < UP_NY; ++i) telemetry_values[i] = (float)y[i];
            for (i = 0; i < UP_DUTIES; ++i) telemetry_values[UP_NY + i] = (float)duty[i];
            telemetry_battery = battery;
            telemetry_time = micros();
            telemetry_field = 0;
            telemetry_length = telemetry_sent = 0;
        }
    }
    for (i = 0; i < TELEMETRY_FIELDS && telemetry_field >= 0; ++i) {
        int length = up_telemetry_part(telemetry_text, (int)sizeof telemetry_text,
                                       telemetry_length, telemetry_field, telemetry_time,
                                       telemetry_values, n, telemetry_battery);
        if (length == 0) {  /* cannot fit: leave the line out */
            telemetry_field = -1;
            telemetry_length = telemetry_sent = 0;
            ++telemetry_dropped;
            break;
        }
        telemetry_length = length;
        telemetry_field = telemetry_field == n + 2 ? -1 : telemetry_field + 1;
    }
    if (telemetry_field < 0) telemetry_drain();
}

static uint8_t last_block[14];  /* the last burst, to tell a frozen part from a live one */

/* the part's accelerometer and gyro now; false when the bus or the part fails, and when the
   14 bytes are all one value (a bus held at one level reads so) or the last read's again (a
   live part's noise never repeats all six axes): the loop then predicts, and stops the
   motors when that lasts SENSOR_TIMEOUT_US */
static bool read_imu(float accel[3], float gyro[3]) {
    int16_t words[7];
    uint8_t block[14];
    bool flat = true, same = true;
    int i;
    Wire.beginTransmission(IMU_ADDRESS);
    Wire.write((uint8_t)0x3B);  /* ACCEL_XOUT_H: a 14-byte burst */
    if (Wire.endTransmission(false) != 0) return false;
    if (Wire.requestFrom(IMU_ADDRESS, (uint8_t)14) != 14) return false;
    for (i = 0; i < 14; ++i) {
        block[i] = (uint8_t)Wire.read();
        flat = flat && block[i] == block[0];
        same = same && block[i] == last_block[i];
        last_block[i] = block[i];
    }
    if (flat || same) return false;
    for (i = 0; i < 7; ++i) words[i] = (int16_t)(((uint16_t)block[2 * i] << 8) | block[2 * i + 1]);
    for (i = 0; i < 3; ++i) {
        accel[i] = words[i] * ACCEL_SCALE;
        gyro[i] = words[4 + i] * GYRO_SCALE - gyro_bias[i];
    }
    return true;
}

/* one register of the part, or -1 when the bus or the part does not answer */
static int read_register(uint8_t reg) {
    Wire.beginTransmission(IMU_ADDRESS);
    Wire.write(reg);
    if (Wire.endTransmission(false) != 0) return -1;
    if (Wire.requestFrom(IMU_ADDRESS, (uint8_t)1) != 1) return -1;
    return Wire.read();
}

static void write_register(uint8_t reg, uint8_t value) {
    Wire.beginTransmission(IMU_ADDRESS);
    Wire.write(reg);
    Wire.write(value);
    Wire.endTransmission();
}

/* an edge of channel A: forward when A and B differ after it; of B: when they agree */
static void on_left(void) {
    counts_left += digitalRead(ENC_L_A) == digitalRead(ENC_L_B) ? -1 : 1;
}
static void on_right(void) {
    counts_right += digitalRead(ENC_R_A) == digitalRead(ENC_R_B) ? 1 : -1;
}
#if UP_DECODING == 4
static void on_left_b(void) {
    counts_left += digitalRead(ENC_L_A) == digitalRead(ENC_L_B) ? 1 : -1;
}
static void on_right_b(void) {
    counts_right += digitalRead(ENC_R_A) == digitalRead(ENC_R_B) ? -1 : 1;
}
#endif

/* the duties to the H-bridges (left, right), and in duty what the PWM applies: analogWrite's
   8 bits, 1/255 steps (what the telemetry logs, so that a fit sees the duty that drove) */
static void motors(float duty[2]) {
    int m, level;
    for (m = 0; m < 2; ++m) {
        float d = MOTOR_SIGN[m] * duty[m];
        if (d > 1.0f) d = 1.0f;
        if (d < -1.0f) d = -1.0f;
        level = (int)(fabs(d) * 255.0f + 0.5f);
        digitalWrite(MOTOR_PINS[m][0], d > 0.0f ? HIGH : LOW);
        digitalWrite(MOTOR_PINS[m][1], d < 0.0f ? HIGH : LOW);
        analogWrite(MOTOR_PINS[m][2], level);
        duty[m] = MOTOR_SIGN[m] * (d < 0.0f ? -1.0f : 1.0f) * (float)level / 255.0f;
    }
}

static void stop_motors(void) {
    float off[2] = {0.0f, 0.0f};
    motors(off);
    stopped = true;
}

void setup() {
    float accel[3], gyro[3], sum[3] = {0.0f, 0.0f, 0.0f};
    int i, k;
    for (i = 0; i < 2; ++i)
        for (k = 0; k < 3; ++k) pinMode(MOTOR_PINS[i][k], OUTPUT);
    stop_motors();
    Serial.begin(UP_BAUD);
    Wire.begin();
    Wire.setClock(400000UL);
#if defined(WIRE_HAS_TIMEOUT)
    Wire.setWireTimeout(WIRE_TIMEOUT_US, true);  /* a hung bus ends the read, not the loop */
#endif
    if (read_register(0x75) != 0x68) {  /* WHO_AM_I: no MPU-6050 answers at IMU_ADDRESS */
        Serial.println("MPU-6050 not found: the motors stay off");
        stopped = true;
        return;
    }
    Serial.println("MPU-6050 ok");
    write_register(0x6B, 0x80);  /* PWR_MGMT_1: reset */
    delay(100);
    write_register(0x6B, 0x01);  /* awake, PLL with the X gyro */
    write_register(0x1A, UP_DLPF_CFG);     /* CONFIG: the DLPF */
    write_register(0x19, 0);               /* SMPLRT_DIV */
    write_register(0x1B, UP_FS_SEL << 3);  /* GYRO_CONFIG: the gyro's range */
    write_register(0x1C, UP_AFS_SEL << 3); /* ACCEL_CONFIG: the accelerometer's range */
    for (k = 0; k < CALIBRATION_SAMPLES; ++k) {
        if (read_imu(accel, gyro))
            for (i = 0; i < 3; ++i) sum[i] += gyro[i];
        delay(5);
    }
    for (i = 0; i < 3; ++i) gyro_bias[i] = sum[i] / CALIBRATION_SAMPLES;
    pinMode(ENC_L_A, INPUT_PULLUP);
    pinMode(ENC_L_B, INPUT_PULLUP);
    pinMode(ENC_R_A, INPUT_PULLUP);
    pinMode(ENC_R_B, INPUT_PULLUP);
    attachInterrupt(digitalPinToInterrupt(ENC_L_A), on_left, CHANGE);
    attachInterrupt(digitalPinToInterrupt(ENC_R_A), on_right, CHANGE);
#if UP_DECODING == 4
    attachInterrupt(digitalPinToInterrupt(ENC_L_B), on_left_b, CHANGE);
    attachInterrupt(digitalPinToInterrupt(ENC_R_B), on_right_b, CHANGE);
#endif
    up_reset(&loop_state, 0);
    if (TELEMETRY_EVERY != 0U) Serial.println(UP_TELEMETRY_HEADER);
    stopped = false;
    next_deadline = micros() + PERIOD_US;
    last_reading = micros();
}

void loop() {
    up_real y[UP_NY], x_hat[UP_NX_HAT];
    float accel[3], gyro[3], battery = 0.0f;
    long left, right;
#if UP_TURNING
    up_real duty[2], cmd[2];
#else
    up_real duty;
#endif
    float out[2];
    while ((long)(micros() - next_deadline) < 0) {
    }
    UP_MARK(1);
    if ((unsigned long)(micros() - next_deadline) > MAX_LATE_US) stop_motors();  /* overrun */
    next_deadline += PERIOD_US;  /* absolute deadlines: no drift */
    if (stopped) return;
    if (read_imu(accel, gyro)) {
        last_reading = micros();
        y[0] = FWD_SIGN * accel[FWD_AXIS];
        y[1] = UP_SIGN * accel[UP_AXIS];
        y[2] = PITCH_SIGN * gyro[PITCH_AXIS];
#if UP_TURNING
        y[3] = UP_SIGN * gyro[UP_AXIS];  /* yaw: about the body up axis */
#endif
    } else {
#if UP_TURNING
        y[0] = y[1] = y[2] = y[3] = NAN;  /* the estimator predicts through a missing reading */
#else
        y[0] = y[1] = y[2] = NAN;  /* the estimator predicts through a missing reading */
#endif
        if ((unsigned long)(micros() - last_reading) > SENSOR_TIMEOUT_US) {
            stop_motors();  /* no IMU for too long: it cannot balance blind */
            return;
        }
    }
    noInterrupts();
    left = counts_left;
    right = counts_right;
    interrupts();
#if UP_TURNING
    y[4] = (float)left * RAD_PER_COUNT;
    y[5] = (float)right * RAD_PER_COUNT;
#elif UP_ENCODER
    y[3] = 0.5f * (float)(left + right) * RAD_PER_COUNT;
#else
    (void)left; (void)right;
#endif
    if (BATTERY_VOLTS_PER_COUNT > 0.0f) battery = analogRead(BATTERY_PIN) * BATTERY_VOLTS_PER_COUNT;
    read_serial();
#if UP_TURNING
    cmd[0] = (up_real)command[0];
    cmd[1] = (up_real)command[1];
    if (experimenting) duty[0] = duty[1] = (up_real)experiment_duty;  /* open loop */
    else {
        UP_PIL_INPUT();
        UP_MARK(2);
        up_step(&loop_state, y, battery, cmd, x_hat, duty);
        UP_PIL_OUTPUT(duty[0], duty[1]);  /* kept before the mark that says they are there */
        UP_MARK(3);
    }
    out[0] = (float)duty[0];
    out[1] = (float)duty[1];
    motors(out);  /* out: what the PWM applied, logged */
    UP_MARK(5);
    duty[0] = (up_real)out[0];
    duty[1] = (up_real)out[1];
    telemetry(y, duty, battery);
#else
    if (balance_experiment) {  /* it drives at the experiment's speed */
        reference[0] += (up_real)(balance_speed * UP_DT);
        reference[1] = (up_real)balance_speed;
        up_reference(&loop_state, reference);
    }
    if (experimenting) {
        duty = (up_real)experiment_duty;  /* open loop: the experiment's script */
    } else {
        UP_PIL_INPUT();
        UP_MARK(2);
        duty = up_step(&loop_state, y, battery, x_hat);
        UP_PIL_OUTPUT(duty, x_hat[2]);  /* kept before the mark that says they are there */
        UP_MARK(3);
    }
    if (balance_experiment && !experimenting && !up_tripped(&loop_state)) {
        duty += (up_real)excitation();  /* the estimator is told the whole command */
        if (duty > 1) duty = 1;
        if (duty < -1) duty = -1;
        loop_state.believed = up_expected_input(&loop_state, duty);
    }
    out[0] = out[1] = (float)duty;
    motors(out);  /* out: what the PWM applied, logged */
    UP_MARK(5);
    duty = (up_real)out[0];
    telemetry(y, &duty, battery);
#endif
    UP_MARK(4);
}
