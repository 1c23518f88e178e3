// Serialises a PickleValue tree (see pickle.h) as a protocol-3 pickle that Python reads
// with pickle.load / numpy.load(allow_pickle=True): None, bool, int, float, str, bytes,
// list, tuple, dict, and NumPy arrays / scalars (numpy_pickle.h) through
// numpy.core.multiarray._reconstruct, exactly as numpy itself pickles them.
#pragma once

#include <string>
#include <vector>

#include "dedode/io/numpy_pickle.h"
#include "dedode/io/pickle.h"

namespace dedode::io {

// Low-level opcode emitter shared by the value writer and io::SaveStateDict.
class PickleEncoder {
 public:
  std::string out;
  void U32(uint32_t v);
  void Str(const std::string& s);                     // BINUNICODE
  void Bytes(const std::string& s);                   // BINBYTES
  void Int(int64_t v);                                // BININT1 / BININT / LONG1
  void Float(double f);                               // BINFLOAT
  void Global(const char* module, const char* name);  // GLOBAL
  void IntTuple(const std::vector<int64_t>& v);       // MARK ints TUPLE
};

std::string Pickle(const PickleValue& value);

// Writes np.save-compatible .npy holding a pickled object (0-d object array), as
// np.save(path, obj, allow_pickle=True) does; np.load(path, allow_pickle=True).item()
// returns the object.
void WriteNpyObject(const PickleValue& value, const std::string& path);
// Writes a raw pickle file (what LoFTR's scene-info ".npz" files are).
void WritePickleFile(const PickleValue& value, const std::string& path);

// Value builders.
PickleValuePtr MakeDict(std::vector<std::pair<std::string, PickleValuePtr>> items);
PickleValuePtr MakeList(std::vector<PickleValuePtr> items);
PickleValuePtr MakeTuple(std::vector<PickleValuePtr> items);
// Numeric array: kind 'f'/'i'/'u'/'b', little-endian data in C order.
PickleValuePtr MakeNumpyArray(char kind, int itemsize, std::vector<int64_t> shape, std::string data);
PickleValuePtr MakeNumpyF64(std::vector<int64_t> shape, const std::vector<double>& values);
PickleValuePtr MakeNumpyI64(std::vector<int64_t> shape, const std::vector<int64_t>& values);
PickleValuePtr MakeNumpyObjectArray(std::vector<PickleValuePtr> items);  // 1-D
PickleValuePtr MakeNumpyScalarF64(double v);

}  // namespace dedode::io
