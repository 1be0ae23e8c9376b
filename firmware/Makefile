# mirrorscan firmware: plain make with Debian's gcc-avr + avr-libc + arduino-core-avr.
#
#   make                     build/mirrorscan.elf and .hex (the default)
#   make size                flash / RAM use (avr-size)
#   make flash PORT=/dev/ttyACM0   upload with avrdude (Uno bootloader, 115200)
#   make host-test           build and run the C unit tests with the machine's gcc
#   make clean
#
# The Arduino core is compiled once into build/core/libcore.a (avr-gcc-ar), so only what
# the firmware references is linked: e.g. HardwareSerial's ISRs stay out (we own USART0).

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_AVR)/cores/arduino
VARIANT_DIR := $(ARDUINO_AVR)/variants/standard

MCU     := atmega328p
F_CPU   := 16000000L
PORT    ?= /dev/ttyACM0
PROG_BAUD ?= 115200

SKETCH  := mirrorscan/mirrorscan.ino
SRC_DIR := mirrorscan/src
BUILD   ?= build
ELF     := $(BUILD)/mirrorscan.elf
HEX     := $(BUILD)/mirrorscan.hex

CC      := avr-gcc
CXX     := avr-g++
AR      := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE    := avr-size
AVRDUDE := avrdude

DEFS     := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO \
            -DARDUINO_ARCH_AVR -DDECIMAL_DIG=__DECIMAL_DIG__
INCLUDES := -I$(CORE_DIR) -I$(VARIANT_DIR)
OPT      := -Os -g -flto -ffunction-sections -fdata-sections
CFLAGS_COMMON   := $(DEFS) $(INCLUDES) $(OPT) -MMD -MP
CXXFLAGS_COMMON := $(CFLAGS_COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics \
                   -fpermissive -Wno-error=narrowing
# our code is warning-clean with -Wall -Wextra; the vendored core is built as the IDE does (-w)
OUR_WARN  := -Wall -Wextra
CORE_WARN := -w

FW_C   := $(wildcard $(SRC_DIR)/*.c)
FW_CPP := $(wildcard $(SRC_DIR)/*.cpp)
FW_OBJ := $(patsubst $(SRC_DIR)/%,$(BUILD)/fw/%.o,$(FW_C) $(FW_CPP)) $(BUILD)/fw/mirrorscan.ino.o

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst %,$(BUILD)/core/%.o,$(notdir $(CORE_C) $(CORE_CPP) $(CORE_S)))
CORE_LIB := $(BUILD)/core/libcore.a

vpath %.c   $(CORE_DIR)
vpath %.cpp $(CORE_DIR)
vpath %.S   $(CORE_DIR)

.PHONY: all hex size flash host-test clean
all: $(ELF) $(HEX)
hex: $(HEX)

$(BUILD)/fw/%.c.o: $(SRC_DIR)/%.c | $(BUILD)/fw
	$(CC) -c $(CFLAGS_COMMON) -std=gnu11 $(OUR_WARN) $< -o $@

$(BUILD)/fw/%.cpp.o: $(SRC_DIR)/%.cpp | $(BUILD)/fw
	$(CXX) -c $(CXXFLAGS_COMMON) $(OUR_WARN) $< -o $@

$(BUILD)/fw/mirrorscan.ino.o: $(SKETCH) | $(BUILD)/fw
	$(CXX) -c $(CXXFLAGS_COMMON) $(OUR_WARN) -x c++ -include Arduino.h $< -o $@

$(BUILD)/core/%.c.o: %.c | $(BUILD)/core
	$(CC) -c $(CFLAGS_COMMON) -std=gnu11 $(CORE_WARN) $< -o $@

$(BUILD)/core/%.cpp.o: %.cpp | $(BUILD)/core
	$(CXX) -c $(CXXFLAGS_COMMON) $(CORE_WARN) $< -o $@

$(BUILD)/core/%.S.o: %.S | $(BUILD)/core
	$(CC) -c $(DEFS) $(INCLUDES) -g -x assembler-with-cpp -flto -MMD -MP $< -o $@

$(CORE_LIB): $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

$(ELF): $(FW_OBJ) $(CORE_LIB)
	$(CC) -mmcu=$(MCU) -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections $(OUR_WARN) \
	    -o $@ $(FW_OBJ) $(CORE_LIB) -lm

$(HEX): $(ELF)
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/fw $(BUILD)/core $(BUILD)/host:
	mkdir -p $@

size: $(ELF)
	$(SIZE) -C --mcu=$(MCU) $(ELF) 2>/dev/null || $(SIZE) $(ELF)

flash: $(HEX)
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b $(PROG_BAUD) -D -U flash:w:$(HEX):i

# ---- host unit tests (portable modules only, the machine's gcc) -------------
HOST_CC     ?= gcc
HOST_CFLAGS := -std=gnu99 -O1 -g -Wall -Wextra -Werror -I$(SRC_DIR) -Itest
# every C module (AVR-only code is inside #ifdef __AVR__), the fake HAL and the tests
HOST_SRC    := $(FW_C) $(wildcard test/*.c)
HOST_BIN    := $(BUILD)/host/test_firmware

$(HOST_BIN): $(HOST_SRC) $(wildcard $(SRC_DIR)/*.h) $(wildcard test/*.h) | $(BUILD)/host
	$(HOST_CC) $(HOST_CFLAGS) $(HOST_SRC) -o $@ -lm

# the shared vectors (tests/vectors/frames.json) reach the C test as plain text lines
VECTORS_JSON ?= ../tests/vectors/frames.json
VECTORS_TXT  := $(BUILD)/host/vectors.txt

$(VECTORS_TXT): $(VECTORS_JSON) test/vectors_to_text.py | $(BUILD)/host
	python3 test/vectors_to_text.py $< > $@

host-test: $(HOST_BIN) $(VECTORS_TXT)
	$(HOST_BIN) --vectors $(VECTORS_TXT)

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/fw/*.d $(BUILD)/core/*.d)
