/* The part of the Arduino core the exported sketch uses, declared for a host compile check
   (the real core provides these; the check is that the sketch compiles warning-free). */
#ifndef ARDUINO_STUB_H
#define ARDUINO_STUB_H
#include <stddef.h>
#include <stdint.h>
#include <math.h>
#define HIGH 1
#define LOW 0
#define INPUT_PULLUP 2
#define OUTPUT 1
#define RISING 3
#define CHANGE 1
#define A0 14
#define A1 15
#define A2 16
#define A3 17
#define A6 20
#define A7 21
unsigned long micros(void);
void delay(unsigned long ms);
void pinMode(uint8_t pin, uint8_t mode);
void digitalWrite(uint8_t pin, uint8_t value);
int digitalRead(uint8_t pin);
void analogWrite(uint8_t pin, int value);
int analogRead(uint8_t pin);
int digitalPinToInterrupt(uint8_t pin);
void attachInterrupt(int interrupt, void (*isr)(void), int mode);
void noInterrupts(void);
void interrupts(void);
#ifdef __cplusplus
class HardwareSerial {  /* the serial port, as far as the sketches use it */
public:
    void begin(unsigned long baud);
    int available();
    int read();
    int availableForWrite();
    size_t write(const uint8_t *buffer, size_t size);
    size_t println(const char *text);
};
extern HardwareSerial Serial;
#endif
#endif
