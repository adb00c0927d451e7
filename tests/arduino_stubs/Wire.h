/* Arduino's Wire (TwoWire), as far as the exported sketch uses it (host compile check). */
#ifndef WIRE_STUB_H
#define WIRE_STUB_H
#include <stdint.h>
class TwoWire {
public:
    void begin();
    void setClock(unsigned long hz);
    void beginTransmission(uint8_t address);
    uint8_t endTransmission(bool stop = true);
    uint8_t requestFrom(uint8_t address, uint8_t count);
    unsigned long write(uint8_t value);
    int read();
};
extern TwoWire Wire;
#endif
